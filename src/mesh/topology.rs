//! Topology of a triangle mesh: edges, one-rings, vertex-to-face lists, boundary loops, connected components.

use crate::mesh::TriMesh;

/// Placeholder during development.
#[derive(Debug, Clone)]
pub struct Topology {
    component: Vec<Option<usize>>,
    count: usize,
}

impl Topology {
    pub fn build(mesh: &TriMesh) -> Self {
        Topology { component: vec![Some(0); mesh.positions.len()], count: 1 }
    }
    pub fn component_count(&self) -> usize {
        self.count
    }
    pub fn component_of(&self, v: usize) -> Option<usize> {
        self.component[v]
    }
}
