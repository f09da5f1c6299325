//! Welding: one solver vertex per distinct position.
//!
//! glTF (and OBJ with `v/vt`) split a vertex wherever UVs or normals differ;
//! the solver must see one vertex per position or the surface tears under
//! deformation. Solver vertex *i* is the *i*-th distinct position in order of
//! first appearance (docs/http.md, "Vertex indices"); positions are compared
//! bit-for-bit (no tolerance) at the f32 precision the asset stores them in,
//! with `-0.0 == 0.0`: two positions that only f64 tells apart are one glTF
//! position, so they must be one solver vertex, or an exported template would
//! import again with other vertex indices.

use std::collections::HashMap;

/// Result of [`weld`].
#[derive(Debug, Clone, PartialEq)]
pub struct Welded {
    /// #W distinct positions, in order of first appearance.
    pub positions: Vec<[f64; 3]>,
    /// #V original vertex -> welded index.
    pub original_to_welded: Vec<u32>,
}

impl Welded {
    /// Remap triangles given in original indices to welded indices.
    pub fn remap(&self, triangles: &[[u32; 3]]) -> Vec<[u32; 3]> {
        triangles
            .iter()
            .map(|t| t.map(|v| self.original_to_welded[v as usize]))
            .collect()
    }
}

fn key(p: &[f64; 3]) -> [u32; 3] {
    // As stored (f32); +0.0 and -0.0 are the same position.
    p.map(|c| {
        let f = c as f32;
        if f == 0.0 {
            0
        } else {
            f.to_bits()
        }
    })
}

/// Weld `positions` (#V by 3) into positions distinct in f32 (#W by 3);
/// each keeps the f64 value of its first appearance.
///
/// A list without duplicates keeps its order and indices exactly.
pub fn weld(positions: &[[f64; 3]]) -> Welded {
    let mut first: HashMap<[u32; 3], u32> = HashMap::with_capacity(positions.len());
    let mut out = Vec::with_capacity(positions.len());
    let map = positions
        .iter()
        .map(|p| {
            *first.entry(key(p)).or_insert_with(|| {
                out.push(*p);
                (out.len() - 1) as u32
            })
        })
        .collect();
    Welded {
        positions: out,
        original_to_welded: map,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_indices_without_duplicates() {
        let p = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let w = weld(&p);
        assert_eq!(w.positions, p);
        assert_eq!(w.original_to_welded, vec![0, 1, 2]);
    }

    #[test]
    fn merges_duplicates_in_order_of_first_appearance() {
        let p = vec![
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [-0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
        ];
        let w = weld(&p);
        assert_eq!(w.positions.len(), 3);
        assert_eq!(w.original_to_welded, vec![0, 1, 0, 1, 2]);
        assert_eq!(w.remap(&[[0, 3, 4]]), vec![[0, 1, 2]]);
    }

    /// Positions that only f64 tells apart are one position as stored (f32):
    /// one vertex, with the first one's value.
    #[test]
    fn merges_positions_equal_in_f32() {
        let a = 0.1;
        let b = 0.1 + 1e-12;
        assert_ne!(a, b);
        assert_eq!(a as f32, b as f32);
        let p = vec![
            [a, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [b, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [1e-50, 0.0, -0.0],
        ];
        let w = weld(&p);
        assert_eq!(w.original_to_welded, vec![0, 1, 0, 2, 2]);
        assert_eq!(
            w.positions,
            vec![[a, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
        );
        // Distinct in f32: kept apart, however close.
        let c = f64::from(f32::from_bits((0.1f32).to_bits() + 1));
        assert_eq!(weld(&[[a, 0.0, 0.0], [c, 0.0, 0.0]]).positions.len(), 2);
    }
}
