//! File formats: glTF 2.0 (GLB and .gltf with embedded buffers), OBJ and OFF
//! import, and export of the *same* asset with new positions, normals and
//! tangents.

pub mod asset;
pub mod error;
mod frames;
pub mod gltf_export;
pub mod gltf_import;
mod gltf_rules;
pub mod obj;
pub mod off;
pub mod surface;

pub use asset::{Asset, ExportFormat, Format};
pub use error::{ExportError, ImportError};
pub use surface::Surface;
