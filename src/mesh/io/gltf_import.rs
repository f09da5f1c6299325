//! glTF 2.0 import (GLB and .gltf with embedded buffers), hardened against
//! malformed input.

use super::asset::{Document, PrimInstance};
use super::error::ImportError;

/// One primitive instance as read: local positions and triangles.
pub(crate) struct ImportedPrim {
    pub instance: PrimInstance,
    /// #G by 3 local-space positions (sparse substitutions applied).
    pub local_positions: Vec<[f32; 3]>,
    /// #T by 3 indices into `local_positions`.
    pub triangles: Vec<[u32; 3]>,
}

/// A parsed document and its primitive instances in solver order.
pub(crate) struct Imported {
    pub doc: Document,
    pub prims: Vec<ImportedPrim>,
}

pub(crate) fn read_glb(_bytes: &[u8]) -> Result<Imported, ImportError> {
    Err(ImportError::Unsupported("GLB import".into()))
}

pub(crate) fn read_gltf(_bytes: &[u8]) -> Result<Imported, ImportError> {
    Err(ImportError::Unsupported("glTF import".into()))
}
