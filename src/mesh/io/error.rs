//! Import and export errors, shared by every format.

use thiserror::Error;

use crate::mesh::MeshError;

/// Why an uploaded file was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ImportError {
    /// A text format (OBJ, OFF) could not be parsed.
    #[error("{format} line {line}: {message}")]
    Syntax {
        format: &'static str,
        line: usize,
        message: String,
    },
    /// The glTF document or its buffers are malformed.
    #[error("glTF: {0}")]
    Gltf(String),
    /// A valid glTF feature this service does not support (an extension such as
    /// KHR_draco_mesh_compression, a primitive mode, external buffers, ...).
    #[error("unsupported: {0}")]
    Unsupported(String),
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error("the file contains no triangles")]
    NoTriangles,
    #[error("the body is not a recognised mesh format (GLB, glTF, OBJ, OFF)")]
    UnknownFormat,
    #[error("the mesh has {count} vertices; the limit is {limit}")]
    TooManyVertices { count: usize, limit: usize },
}

/// Why an export failed (never caused by user input: positions are validated
/// before they reach the exporter).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ExportError {
    #[error("expected {expected} positions, got {got}")]
    WrongLength { expected: usize, got: usize },
    #[error("glTF serialisation failed: {0}")]
    Serialize(String),
}
