//! Sessions and the service core below the HTTP layer.
//!
//! [`Service`] owns the templates, the sessions (`id → Arc<Slot>`), the
//! embedded [`store::Store`], the bounded [`cpu::CpuPool`] and the
//! factorization memory accounting. The HTTP layer (`api`) parses requests
//! into the typed commands of [`spec`] and calls it.
//!
//! Where things are:
//! - [`handles`]: `PUT /handles`, the hot path; [`solve`] is its blocking
//!   part (resolve the handle set, factorize within the budget, solve,
//!   encode); `repeat` recognises a repeat of the current set, which changes
//!   nothing; `change` is the critical section and commit every change of a
//!   session runs;
//! - [`sketch`]: `/align` and `/strokes`, on the same critical section and
//!   commit as the handles;
//! - [`sessions`]: opening, reading and deleting sessions, expiry;
//! - [`uploads`]: uploading, reading and deleting templates;
//! - [`load`]: restoring templates and sessions from the store at start;
//! - [`service`]: the [`Service`] itself (readiness, counts, metrics);
//! - [`slot`]: one session in memory; [`budget`]: the memory budget and eviction;
//! - [`spec`]: typed commands and their resolution against a mesh;
//!   [`sketch_spec`]: the sketch command;
//! - [`record`] and [`store`]: what is persisted and where;
//! - [`tenant`]: who may see a template or session (its owner);
//! - [`template`], [`encode`], [`cpu`], [`error`].
//!
//! Rules it keeps:
//! - a template or session of another tenant is found nowhere: every lookup
//!   by id ([`Service::template`], [`Service::session`]) and every listing
//!   checks the owner, and a foreign id is not found, like an unknown one;
//! - one change at a time per session, in arrival order (a fair tokio mutex
//!   per session); sessions run in parallel; reads see the last acknowledged
//!   [`slot::Snapshot`] without waiting;
//! - CPU work (import, solve, encode) runs on the blocking pool behind the CPU
//!   pool's bound; a change is admitted ([`queue`]) before it waits, and over
//!   capacity is refused at once ([`Error::Busy`]) or, a waiting move, is
//!   superseded by the next move of its session ([`Error::Superseded`]);
//! - the engine state of all sessions stays within the memory budget: idle
//!   sessions are evicted to make room ([`budget`]);
//! - a change is written to the store before it is acknowledged, and a failed
//!   request changes nothing (the engine state, a cache, is dropped when a
//!   failure may have touched it);
//! - the factorization (inside the session's `Deformer`) is rebuilt lazily
//!   from the record after a restart; the acknowledged positions are stored,
//!   so `GET /mesh` answers exactly what was acknowledged, and the next
//!   iterative solve continues from them.

pub mod budget;
mod change;
pub mod cpu;
pub mod encode;
pub mod error;
pub mod handles;
pub mod load;
pub mod queue;
pub mod record;
mod repeat;
pub mod service;
pub mod sessions;
pub mod sketch;
pub mod sketch_spec;
pub mod slot;
pub mod solve;
pub mod spec;
pub mod store;
pub mod template;
pub mod tenant;
pub mod uploads;

pub use cpu::{CpuPool, CpuStats, JobError};
pub use encode::{AlignmentFigures, Encoding, FitFigures, SketchFigures, SolveFigures};
pub use error::{CorrespondencePart, Error, HandlePart, Location, SelectorPart};
pub use load::LoadReport;
pub use record::SessionRecord;
pub use service::{Service, Stats};
pub use slot::{Slot, Snapshot};
pub use spec::{HandleSpec, HandlesSpec, Selector, SessionSpec, Target, TargetKind};
pub use store::{Store, StoreError, StoreFault};
pub use template::Template;
pub use tenant::Tenant;

/// A mesh answer, ready for HTTP.
#[derive(Debug, Clone)]
pub struct Answer {
    pub body: Vec<u8>,
    pub content_type: &'static str,
    pub revision: u64,
    /// `Some` for answers of a solve.
    pub refactorized: Option<bool>,
    /// Phases in milliseconds, for Server-Timing (factorize only when it ran).
    pub timings_ms: Vec<(&'static str, f64)>,
    /// The figures of a sketch answer, for its headers.
    pub sketch: Option<SketchFigures>,
}

/// Run blocking work (store I/O) off the async executor.
pub(crate) async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, Error> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Error::Internal(format!("a blocking task failed: {e}")))
}

/// Milliseconds since the Unix epoch (session idle times).
pub(crate) fn wall_ms() -> u64 {
    use std::time::{SystemTime, UNIX_EPOCH};
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}
