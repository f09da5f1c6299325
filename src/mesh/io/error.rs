//! Import and export errors, shared by every format.

use thiserror::Error;

use super::asset::Format;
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
    /// A valid glTF feature this service does not support (a primitive mode,
    /// external buffers, a GLB version other than 2, ...).
    #[error("unsupported: {0}")]
    Unsupported(String),
    /// An extension that changes how geometry is stored or decoded
    /// (compression, quantization): the POSITION data cannot be read or
    /// rewritten. `pointer` is where the document names it (JSON pointer).
    #[error(
        "unsupported: extension {extension} (at {pointer}) compresses or quantizes the geometry, \
         which this service cannot read or rewrite; upload the asset without it"
    )]
    GeometryExtension { extension: String, pointer: String },
    /// The document breaks a rule of glTF 2.0 at `pointer` (a JSON pointer
    /// into the glTF): an index count that makes no whole triangle, a sparse
    /// index out of range or out of order, a node hierarchy that is no forest.
    #[error("glTF: {message} (at {pointer})")]
    Invalid { message: String, pointer: String },
    /// A valid glTF feature this service does not read, at `pointer`: an
    /// asset version other than 2.x, an external buffer URI.
    #[error("unsupported: {message} (at {pointer})")]
    UnsupportedAt { message: String, pointer: String },
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error("the file contains no triangles")]
    NoTriangles,
    #[error("the body is not a recognised mesh format (GLB, glTF, OBJ, OFF)")]
    UnknownFormat,
    /// The Content-Type names a format (or no mesh format) but the bytes are
    /// another mesh format.
    #[error(
        "Content-Type {received} does not match the body, which is {}: send it as {}",
        body.describe(),
        body.media_type()
    )]
    ContentTypeMismatch { received: String, body: Format },
    /// A Content-Type that names no mesh format, over bytes that are none.
    #[error(
        "Content-Type {0} is not a mesh format: send model/gltf-binary, model/gltf+json, \
         model/obj or model/off (text/plain and application/octet-stream are sniffed)"
    )]
    UnsupportedMediaType(String),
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
