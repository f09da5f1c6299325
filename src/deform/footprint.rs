//! Heap bytes of the engine's arrays, so the service's memory budget can
//! count a session's mesh state (operators, positions, work buffers) beside
//! its factorization. Counts capacities, not lengths: what is allocated.

use faer::Mat;

use super::solver::SparseMatrix;

/// Heap bytes an engine value owns.
pub trait Footprint {
    fn heap_bytes(&self) -> usize;
}

impl<T: Copy> Footprint for Vec<T> {
    fn heap_bytes(&self) -> usize {
        self.capacity() * std::mem::size_of::<T>()
    }
}

impl Footprint for SparseMatrix {
    fn heap_bytes(&self) -> usize {
        let s = self.symbolic();
        (s.col_ptr().len() + s.row_idx().len()) * std::mem::size_of::<usize>()
            + std::mem::size_of_val(self.val())
    }
}

impl Footprint for Mat<f64> {
    fn heap_bytes(&self) -> usize {
        self.nrows() * self.ncols() * std::mem::size_of::<f64>()
    }
}

impl<T: Footprint, E> Footprint for Result<T, E> {
    fn heap_bytes(&self) -> usize {
        self.as_ref().map_or(0, Footprint::heap_bytes)
    }
}

/// Sum of the heap bytes of several values.
pub fn total(parts: &[&dyn Footprint]) -> usize {
    parts.iter().map(|p| p.heap_bytes()).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::deform::solver::sparse_from_triplets;
    use faer::sparse::Triplet;

    #[test]
    fn counts_what_is_allocated() {
        let v: Vec<[f64; 3]> = Vec::with_capacity(10);
        assert_eq!(v.heap_bytes(), 240);
        let m = Mat::<f64>::zeros(4, 3);
        assert_eq!(m.heap_bytes(), 96);
        let a = sparse_from_triplets(
            3,
            3,
            &[
                Triplet::new(0, 0, 1.0),
                Triplet::new(1, 1, 2.0),
                Triplet::new(2, 1, 3.0),
            ],
        )
        .unwrap();
        // 4 column pointers, 3 row indices, 3 values.
        assert_eq!(a.heap_bytes(), 4 * 8 + 3 * 8 + 3 * 8);
        assert_eq!(total(&[&v, &m]), 336);
    }
}
