//! Why a service operation failed, and where in the request the fault lies.
//!
//! Errors name the request part at fault with a typed [`Location`] (the
//! third handle's vertex list, the weight, ...), never with the wire format's
//! spelling: the HTTP layer turns a location into a JSON pointer.

use thiserror::Error;

use super::cpu::JobError;
use super::spec::TargetKind;
use super::store::StoreError;
use crate::mesh::io::ImportError;

/// A part of a request, as the typed commands of [`super::spec`] name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// The template a session is opened on.
    Template,
    /// The method of a session (with its mesh-size limit).
    Method,
    /// A session's anchor selector.
    Anchors(SelectorPart),
    /// A session's region of interest.
    Roi(SelectorPart),
    /// The handle set as a whole.
    Handles,
    /// One handle of the handle set.
    Handle { handle: usize, part: HandlePart },
    /// The sketch's view.
    View,
    /// The strokes as a whole.
    Strokes,
    /// One stroke; `point` its point at fault, if one is.
    Stroke { stroke: usize, point: Option<usize> },
    /// The correspondences as a whole.
    Correspondences,
    /// One correspondence.
    Correspondence {
        index: usize,
        part: CorrespondencePart,
    },
}

/// A part of a correspondence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CorrespondencePart {
    Whole,
    Stroke,
    Point,
    Vertex,
}

/// A part of a selector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SelectorPart {
    /// The explicit vertex list.
    Vertices,
    /// One entry of the explicit vertex list.
    Vertex(usize),
    Sphere,
    Box,
}

/// A part of a handle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandlePart {
    /// The handle as a whole.
    Whole,
    /// Its selector.
    Selector(SelectorPart),
    /// Its target (the form it was given in).
    Target(TargetKind),
}

impl Location {
    /// Handle `handle` as a whole.
    pub fn handle(handle: usize) -> Location {
        Location::Handle {
            handle,
            part: HandlePart::Whole,
        }
    }
}

/// Why a service operation failed. The HTTP layer maps each to a status.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    #[error("no template {id:?}")]
    TemplateNotFound { id: String, at: Option<Location> },
    #[error("no session {id:?}")]
    SessionNotFound { id: String },
    #[error("template {id:?} is built in and cannot be deleted")]
    BuiltinTemplate { id: String },
    #[error("{detail}")]
    Conflict {
        kind: &'static str,
        detail: String,
        at: Option<Location>,
        index: Option<u64>,
    },
    #[error("If-Match names revision(s) {given:?} (strong tags only); the session is at revision {current}")]
    StaleRevision { current: u64, given: Vec<u64> },
    #[error("{detail}")]
    Invalid {
        kind: &'static str,
        detail: String,
        at: Option<Location>,
    },
    #[error("vertex index {index} is out of range (the mesh has {count} vertices)")]
    IndexOutOfRange {
        index: u64,
        count: usize,
        at: Location,
    },
    #[error(transparent)]
    Import(#[from] ImportError),
    #[error("too many sessions: the limit is {limit}; delete one or retry later")]
    TooManySessions { limit: usize },
    #[error(
        "the memory budget is used up by sessions that are busy (none idle to evict); retry later"
    )]
    FactorBudget,
    #[error(
        "this constraint set needs a {needed}-byte factorization, more than the whole budget of {limit} bytes"
    )]
    FactorTooLarge {
        needed: u64,
        limit: u64,
        at: Location,
    },
    #[error("{method} serves meshes of up to {limit} vertices; this one has {vertices}")]
    TooLargeForMethod {
        method: &'static str,
        vertices: usize,
        limit: usize,
    },
    #[error("every CPU worker is busy and the queue is full; retry later")]
    Busy,
    #[error("a newer handle move of this session arrived while this one waited; this one was not applied")]
    Superseded,
    #[error("the request ran out of time and changed nothing")]
    Timeout,
    #[error("the service is starting")]
    Starting,
    #[error("storage failed: {0}")]
    Storage(StoreError),
    #[error("internal error: {0}")]
    Internal(String),
}

impl Error {
    /// A 422-type refusal of the request part `at`.
    pub(crate) fn invalid(kind: &'static str, detail: impl Into<String>, at: Location) -> Error {
        Error::Invalid {
            kind,
            detail: detail.into(),
            at: Some(at),
        }
    }
}

impl From<JobError> for Error {
    fn from(e: JobError) -> Error {
        match e {
            JobError::Busy => Error::Busy,
            JobError::Timeout => Error::Timeout,
            JobError::Panicked(m) => Error::Internal(format!("a worker panicked: {m}")),
        }
    }
}

impl From<StoreError> for Error {
    fn from(e: StoreError) -> Error {
        Error::Storage(e)
    }
}
