//! Authored shading frames under deformation: the NORMAL and TANGENT a glTF
//! asset stores are kept, and turned with the local rotation of the
//! deformation around each vertex instead of being recomputed
//! (docs/http.md "The same asset back").
//!
//! The local rotation of welded vertex *i* is the one ARAP's local step fits
//! (Sorkine & Alexa 2007, eq. 5–6; docs/algorithms.md §4.2) to its one-ring
//! with uniform weights: `R_i` maximising `tr(R S_i)` for
//! `S_i = Σ_{j∈N(i)} (x_j − x_i)(x'_j − x'_i)ᵀ`. Every stored normal and
//! tangent of the glTF vertices welded into *i* turns by `R_i`, so split
//! normals (hard edges, flipped foliage cards) stay split, and a tangent
//! keeps its handedness `w`. A vertex whose one-ring did not move at all
//! keeps its stored values bit for bit, so an answer at zero displacement
//! reproduces the upload's NORMAL and TANGENT exactly.
//!
//! Node transforms: a normal maps local → world by the inverse transpose of
//! the linear part `L` of the world matrix, a tangent by `L` itself; so in
//! local space the stored normal turns by `Lᵀ R L⁻ᵀ` and the tangent by
//! `L⁻¹ R L` (both renormalised).

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::mesh::rotation::{best_rotation_from, covariance};
use crate::mesh::Topology;

/// Vertices per rayon task.
const CHUNK: usize = 2048;

/// Per welded vertex: `None` where neither the vertex nor any neighbour
/// moved (`moved[v]` false for all of them: the stored frame is kept
/// exactly), else the rotation fitted to its one-ring (see the module doc).
pub(crate) fn vertex_rotations(
    rest: &[[f64; 3]],
    deformed: &[[f64; 3]],
    moved: &[bool],
    topology: &Topology,
) -> Vec<Option<Matrix3<f64>>> {
    let mut out = vec![None; rest.len()];
    out.par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(chunk, slots)| {
            for (k, slot) in slots.iter_mut().enumerate() {
                let i = chunk * CHUNK + k;
                let ring = topology.neighbors(i);
                if !moved[i] && ring.iter().all(|&j| !moved[j as usize]) {
                    continue;
                }
                let (xi, yi) = (rest[i], deformed[i]);
                let s = covariance(ring.iter().map(|&j| {
                    let (xj, yj) = (rest[j as usize], deformed[j as usize]);
                    (
                        [xj[0] - xi[0], xj[1] - xi[1], xj[2] - xi[2]],
                        1.0,
                        [yj[0] - yi[0], yj[1] - yi[1], yj[2] - yi[2]],
                    )
                }));
                // Most vertices turn little: Newton from the identity, certified,
                // else the SVD (same answer to ~1e-12).
                *slot = Some(best_rotation_from(&s, &Matrix3::identity()));
            }
        });
    out
}

/// How one primitive instance's stored frames turn: its world matrix's
/// linear part `L` and `L⁻¹`, or nothing for the identity.
pub(crate) struct FrameTransform {
    linear: Option<(Matrix3<f64>, Matrix3<f64>)>,
}

impl FrameTransform {
    /// `linear` and its inverse, `None` when the node is the identity.
    pub(crate) fn new(linear: Option<(Matrix3<f64>, Matrix3<f64>)>) -> FrameTransform {
        FrameTransform { linear }
    }

    /// A stored local normal turned by the world-space rotation `r`:
    /// `Lᵀ R L⁻ᵀ n`, renormalised; the stored value when `r` is `None`.
    pub(crate) fn normal(&self, n: [f32; 3], r: Option<&Matrix3<f64>>) -> [f32; 3] {
        let Some(r) = r else { return n };
        let v = vec3(n);
        let turned = match &self.linear {
            None => r * v,
            Some((l, l_inv)) => l.transpose() * (r * (l_inv.transpose() * v)),
        };
        unit_f32(turned).unwrap_or(n)
    }

    /// A stored local tangent (xyz, handedness w) turned by `r`:
    /// `L⁻¹ R L t`, renormalised, `w` kept; the stored value when `r` is
    /// `None`.
    pub(crate) fn tangent(&self, t: [f32; 4], r: Option<&Matrix3<f64>>) -> [f32; 4] {
        let Some(r) = r else { return t };
        let v = vec3([t[0], t[1], t[2]]);
        let turned = match &self.linear {
            None => r * v,
            Some((l, l_inv)) => l_inv * (r * (l * v)),
        };
        match unit_f32(turned) {
            Some(u) => [u[0], u[1], u[2], t[3]],
            None => t,
        }
    }
}

fn vec3(v: [f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]))
}

/// `v / |v|` in f32, `None` for a zero or non-finite vector (a degenerate
/// stored frame is then kept as it was).
fn unit_f32(v: Vector3<f64>) -> Option<[f32; 3]> {
    let len = v.norm();
    if !(len > 0.0 && len.is_finite()) {
        return None;
    }
    let u = [
        (v[0] / len) as f32,
        (v[1] / len) as f32,
        (v[2] / len) as f32,
    ];
    u.iter().all(|c| c.is_finite()).then_some(u)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::TriMesh;
    use nalgebra::Rotation3;

    #[test]
    fn a_rigid_motion_gives_its_rotation_and_rest_gives_none() {
        let m = TriMesh::unit_tetrahedron();
        let topo = Topology::build(&m);
        let rot = Rotation3::from_euler_angles(0.3, -0.5, 1.1);
        let moved: Vec<[f64; 3]> = m
            .positions
            .iter()
            .map(|p| {
                let v = rot * Vector3::new(p[0], p[1], p[2]) + Vector3::new(2.0, 0.0, -1.0);
                [v[0], v[1], v[2]]
            })
            .collect();
        let all = vec![true; 4];
        for r in vertex_rotations(&m.positions, &moved, &all, &topo) {
            let r = r.expect("moved");
            assert!((r - rot.matrix()).norm() < 1e-12);
        }
        let none = vec![false; 4];
        assert!(vertex_rotations(&m.positions, &m.positions, &none, &topo)
            .iter()
            .all(Option::is_none));
    }

    #[test]
    fn frames_turn_through_the_node_transform() {
        let r =
            *Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2).matrix();
        // Identity node: (1,0,0) turns to (0,1,0); w is kept.
        let id = FrameTransform::new(None);
        let n = id.normal([1.0, 0.0, 0.0], Some(&r));
        assert!((n[0]).abs() < 1e-7 && (n[1] - 1.0).abs() < 1e-7);
        assert_eq!(id.tangent([0.0, 1.0, 0.0, -1.0], Some(&r))[3], -1.0);
        assert_eq!(id.normal([0.3, 0.4, 0.5], None), [0.3, 0.4, 0.5]);
        // Non-uniform scale (x2 along x): a local normal (1,1,0)/√2 is world
        // (1/2, 1, 0) normalised; turned by 90° about z and back to local it
        // is parallel to Lᵀ R L⁻ᵀ n.
        let l = Matrix3::from_diagonal(&Vector3::new(2.0, 1.0, 1.0));
        let l_inv = l.try_inverse().unwrap();
        let t = FrameTransform::new(Some((l, l_inv)));
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let got = t.normal([s, s, 0.0], Some(&r));
        // World normal (0.5,1,0) -> rotated (-1,0.5,0) -> local Lᵀ: (-2,0.5,0).
        let want = Vector3::new(-2.0, 0.5, 0.0).normalize();
        for k in 0..3 {
            assert!((f64::from(got[k]) - want[k]).abs() < 1e-6, "{got:?}");
        }
        // A tangent: world L t = (2,0,0) for t = (1,0,0) -> rotated (0,2,0)
        // -> local L⁻¹: (0,2,0) -> unit (0,1,0).
        let tg = t.tangent([1.0, 0.0, 0.0, 1.0], Some(&r));
        assert!(tg[0].abs() < 1e-7 && (tg[1] - 1.0).abs() < 1e-7 && tg[3] == 1.0);
    }
}
