//! Welding: one solver vertex per distinct position.
//!
//! glTF (and OBJ with `v/vt`) split a vertex wherever UVs or normals differ;
//! the solver must see one vertex per position or the surface tears under
//! deformation. Solver vertex *i* is the *i*-th distinct position in order of
//! first appearance (docs/http.md, "Vertex indices"); positions are compared
//! bit-for-bit (no tolerance), with `-0.0 == 0.0`.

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

fn key(p: &[f64; 3]) -> [u64; 3] {
    // +0.0 and -0.0 are the same position.
    p.map(|c| if c == 0.0 { 0u64 } else { c.to_bits() })
}

/// Weld `positions` (#V by 3) into distinct positions (#W by 3).
///
/// A list without duplicates keeps its order and indices exactly.
pub fn weld(positions: &[[f64; 3]]) -> Welded {
    let mut first: HashMap<[u64; 3], u32> = HashMap::with_capacity(positions.len());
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
}
