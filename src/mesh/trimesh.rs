//! The solver mesh: f64 positions and u32 triangles, validated on construction.
//!
//! [`TriMesh::new`] checks index range and finiteness; geometry checks
//! (degenerate faces, empty meshes) are [`TriMesh::validate_geometry`]:
//! zero-area faces are reported so the operators can handle them, and only a
//! mesh with no usable face at all is refused.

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
    IndexOutOfRange {
        face: usize,
        vertex: u32,
        count: usize,
    },
    #[error("vertex {vertex} has a non-finite coordinate")]
    NonFinite { vertex: usize },
    /// glTF stores f32: a larger coordinate could not be written back.
    #[error("vertex {vertex} has a coordinate outside the f32 range glTF stores")]
    OutOfRange { vertex: usize },
    #[error("face {face} has {corners} corners; only triangles are supported")]
    NotTriangle { face: usize, corners: usize },
    #[error("the mesh has no faces")]
    Empty,
    #[error("every face of the mesh is degenerate (zero area)")]
    AllDegenerate,
}

/// Whether every coordinate of `p` is finite and fits an f32 (what glTF stores).
pub fn storable(p: &[f64; 3]) -> bool {
    p.iter()
        .all(|c| c.is_finite() && c.abs() <= f32::MAX as f64)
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
        if let Some(v) = positions.iter().position(|p| !storable(p)) {
            return Err(MeshError::OutOfRange { vertex: v });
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

    /// Faces of zero area, in increasing order: a repeated vertex index, or
    /// corners collinear within a relative tolerance, i.e.
    /// `|(p1 - p0) x (p2 - p0)| <= DEGENERATE_REL_EPS * l_max^2` where `l_max`
    /// is the longest edge (this also catches coincident corners). Faces with an
    /// out-of-range index (impossible after [`TriMesh::new`]) count as degenerate.
    pub fn degenerate_faces(&self) -> Vec<usize> {
        self.triangles
            .iter()
            .enumerate()
            .filter(|(_, t)| is_degenerate(&self.positions, t))
            .map(|(f, _)| f)
            .collect()
    }

    /// Axis-aligned bounding box `(min, max)` of all positions (referenced or
    /// not); `([0; 3], [0; 3])` for a mesh without vertices.
    pub fn bbox(&self) -> ([f64; 3], [f64; 3]) {
        bbox(&self.positions)
    }

    /// Geometry checks after [`TriMesh::new`]: `Err(Empty)` without faces,
    /// `Err(AllDegenerate)` when every face has zero area, otherwise the
    /// (possibly empty) sorted list of degenerate faces to be handled.
    pub fn validate_geometry(&self) -> Result<Vec<usize>, MeshError> {
        if self.triangles.is_empty() {
            return Err(MeshError::Empty);
        }
        let degenerate = self.degenerate_faces();
        if degenerate.len() == self.triangles.len() {
            return Err(MeshError::AllDegenerate);
        }
        Ok(degenerate)
    }

    /// Signed volume enclosed by the surface, Σ p0 · (p1 × p2) / 6 over faces
    /// (divergence theorem); positive for a closed surface with outward
    /// (counter-clockwise seen from outside) faces. Meaningless for open meshes.
    pub fn signed_volume(&self) -> f64 {
        let mut v = 0.0;
        for t in &self.triangles {
            let (Some(a), Some(b), Some(c)) = (
                self.positions.get(t[0] as usize),
                self.positions.get(t[1] as usize),
                self.positions.get(t[2] as usize),
            ) else {
                continue;
            };
            v += dot(a, &cross(b, c));
        }
        v / 6.0
    }

    /// Total surface area, Σ |(p1 − p0) × (p2 − p0)| / 2.
    pub fn area(&self) -> f64 {
        let mut s = 0.0;
        for t in &self.triangles {
            if let Some(n) = face_cross(&self.positions, t) {
                s += norm(&n);
            }
        }
        s / 2.0
    }
}

/// Relative tolerance of [`TriMesh::degenerate_faces`]: a face is degenerate
/// when twice its area is at most this times its longest edge squared (roughly:
/// its height is below `1e-12` of its longest edge).
pub const DEGENERATE_REL_EPS: f64 = 1e-12;

/// Bounding box `(min, max)` of #V by 3 `positions`; zeros when empty.
pub fn bbox(positions: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let Some(first) = positions.first() else {
        return ([0.0; 3], [0.0; 3]);
    };
    let (mut lo, mut hi) = (*first, *first);
    for p in positions {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: &[f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// (p1 − p0) × (p2 − p0) of face `t`, `None` when an index is out of range.
fn face_cross(positions: &[[f64; 3]], t: &[u32; 3]) -> Option<[f64; 3]> {
    let p0 = positions.get(t[0] as usize)?;
    let p1 = positions.get(t[1] as usize)?;
    let p2 = positions.get(t[2] as usize)?;
    Some(cross(&sub(p1, p0), &sub(p2, p0)))
}

fn is_degenerate(positions: &[[f64; 3]], t: &[u32; 3]) -> bool {
    if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
        return true;
    }
    let (Some(p0), Some(p1), Some(p2)) = (
        positions.get(t[0] as usize),
        positions.get(t[1] as usize),
        positions.get(t[2] as usize),
    ) else {
        return true;
    };
    // Scale by the largest coordinate so that neither the differences nor the
    // squared lengths can overflow (or underflow) for any finite input.
    let m = p0
        .iter()
        .chain(p1)
        .chain(p2)
        .fold(0.0f64, |m, x| m.max(x.abs()));
    if m == 0.0 || !m.is_finite() {
        return m == 0.0;
    }
    let (q0, q1, q2) = (p0.map(|x| x / m), p1.map(|x| x / m), p2.map(|x| x / m));
    let (e0, e1, e2) = (sub(&q1, &q0), sub(&q2, &q1), sub(&q2, &q0));
    let lmax2 = dot(&e0, &e0).max(dot(&e1, &e1)).max(dot(&e2, &e2));
    norm(&cross(&e0, &e2)) <= DEGENERATE_REL_EPS * lmax2
}

#[cfg(test)]
impl TriMesh {
    /// The tetrahedron on the origin and the three unit points, outward
    /// faces: a fixture for unit tests.
    pub(crate) fn unit_tetrahedron() -> TriMesh {
        TriMesh::new(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
        .unwrap()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tri(p: Vec<[f64; 3]>, t: Vec<[u32; 3]>) -> TriMesh {
        TriMesh::new(p, t).expect("valid")
    }

    #[test]
    fn new_rejects_bad_input() {
        assert_eq!(
            TriMesh::new(vec![[0.0; 3]], vec![[0, 0, 1]]),
            Err(MeshError::IndexOutOfRange {
                face: 0,
                vertex: 1,
                count: 1
            })
        );
        assert_eq!(
            TriMesh::new(vec![[0.0, f64::NAN, 0.0]], vec![]),
            Err(MeshError::NonFinite { vertex: 0 })
        );
        assert_eq!(
            TriMesh::new(vec![[0.0; 3], [0.0, -1e39, 0.0]], vec![]),
            Err(MeshError::OutOfRange { vertex: 1 })
        );
        assert!(TriMesh::new(vec![[f32::MAX as f64, 0.0, 0.0]], vec![]).is_ok());
    }

    #[test]
    fn finds_degenerate_faces() {
        let p = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [2.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.5, 1e-9, 0.0],
        ];
        let m = tri(
            p,
            vec![
                [0, 1, 2], // fine
                [0, 0, 2], // repeated index
                [0, 1, 3], // collinear
                [1, 4, 2], // coincident corners 1 and 4
                [0, 3, 5], // thin but not degenerate (height 1e-9 of 2)
            ],
        );
        assert_eq!(m.degenerate_faces(), vec![1, 2, 3]);
        assert_eq!(m.validate_geometry(), Ok(vec![1, 2, 3]));
    }

    #[test]
    fn scale_invariant_tolerance() {
        // Up to what glTF's f32 can store (TriMesh::new refuses more).
        for s in [1e-150, 1e-6, 1.0, 1e6, 1e37] {
            let m = tri(
                vec![
                    [0.0, 0.0, 0.0],
                    [s, 0.0, 0.0],
                    [0.0, s, 0.0],
                    [2.0 * s, 0.0, 0.0],
                ],
                vec![[0, 1, 2], [0, 1, 3]],
            );
            assert_eq!(m.degenerate_faces(), vec![1], "scale {s}");
        }
    }

    #[test]
    fn empty_and_all_degenerate() {
        let m = tri(vec![[0.0; 3]; 3], vec![]);
        assert_eq!(m.validate_geometry(), Err(MeshError::Empty));
        let m = tri(vec![[0.0; 3]; 3], vec![[0, 1, 2], [0, 0, 1]]);
        assert_eq!(m.validate_geometry(), Err(MeshError::AllDegenerate));
    }

    #[test]
    fn bbox_volume_area_of_unit_tetrahedron() {
        let m = TriMesh::unit_tetrahedron();
        assert_eq!(m.bbox(), ([0.0; 3], [1.0; 3]));
        assert!((m.signed_volume() - 1.0 / 6.0).abs() < 1e-15);
        let area = 1.5 + 3f64.sqrt() / 2.0;
        assert!((m.area() - area).abs() < 1e-14);
        assert_eq!(TriMesh::default().bbox(), ([0.0; 3], [0.0; 3]));
    }
}
