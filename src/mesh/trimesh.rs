//! The solver mesh: f64 positions and u32 triangles, validated on construction.

use thiserror::Error;

/// A triangle mesh: #V by 3 positions (f64) and #F by 3 vertex indices.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriMesh {
    pub positions: Vec<[f64; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

/// Why a mesh was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MeshError {
    #[error("triangle {face} references vertex {vertex}, but there are only {count} vertices")]
    IndexOutOfRange { face: usize, vertex: u32, count: usize },
    #[error("vertex {vertex} has a non-finite coordinate")]
    NonFinite { vertex: usize },
    #[error("face {face} has {corners} corners; only triangles are supported")]
    NotTriangle { face: usize, corners: usize },
    #[error("the mesh has no faces")]
    Empty,
    #[error("every face of the mesh is degenerate (zero area)")]
    AllDegenerate,
}

impl TriMesh {
    /// Validate and build. Index range and finiteness are checked here.
    pub fn new(positions: Vec<[f64; 3]>, triangles: Vec<[u32; 3]>) -> Result<Self, MeshError> {
        if let Some(v) = positions
            .iter()
            .position(|p| p.iter().any(|c| !c.is_finite()))
        {
            return Err(MeshError::NonFinite { vertex: v });
        }
        for (f, t) in triangles.iter().enumerate() {
            if let Some(&v) = t.iter().find(|&&v| v as usize >= positions.len()) {
                return Err(MeshError::IndexOutOfRange {
                    face: f,
                    vertex: v,
                    count: positions.len(),
                });
            }
        }
        Ok(TriMesh {
            positions,
            triangles,
        })
    }

    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    pub fn face_count(&self) -> usize {
        self.triangles.len()
    }
}
