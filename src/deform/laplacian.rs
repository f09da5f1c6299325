//! Laplacian (placeholder during development).
use crate::deform::{DeformError, Layout, PreparedMethod, Solution};
use crate::mesh::{Topology, TriMesh};

pub struct Laplacian;

impl Laplacian {
    pub fn new(_mesh: &TriMesh, _topology: &Topology, _weights: crate::deform::Weights) -> Self {
        Laplacian
    }
}

impl PreparedMethod for Laplacian {
    fn prepare(&mut self, _layout: &Layout) -> Result<bool, DeformError> {
        unimplemented!()
    }
    fn solve(&mut self, _layout: &Layout, _initial: &[[f64; 3]]) -> Result<Solution, DeformError> {
        unimplemented!()
    }
    fn factor_bytes(&self) -> usize {
        0
    }
    fn factor_len(&self) -> usize {
        0
    }
}
