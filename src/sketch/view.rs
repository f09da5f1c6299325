//! Sketch views: how world points map to the 2D sketch coordinates `(u, v)`.
//!
//! A sketch is drawn in a view of the template (docs/algorithms.md §8.1): on
//! one of the coordinate planes, or in an orthographic camera. Either way the
//! view is an orthonormal [`Frame`]: rows `r1` (the sketch's u axis, to the
//! right), `r2` (its v axis, up) and `r3 = r1 × r2` (towards the viewer), so
//! the frame is a proper rotation and the view direction is `−r3`. A world
//! point `p` has sketch coordinates `(r1·(p − o), r2·(p − o))` and depth
//! `r3·(p − o)`; depth is what a sketch cannot see.
//!
//! Sketch coordinates are v-up (mathematical orientation): a front end with
//! y-down screen coordinates flips y before sending, otherwise every
//! counter-clockwise rule of the stroke code inverts.
//!
//! The planes: `xz` (the sketch-fitting thesis' setting) has `u = x`, `v = z`
//! and looks along `+y`; `xy` has `u = x`, `v = y` and looks along `−z`; `yz`
//! has `u = y`, `v = z` and looks along `−x`. An orthographic view looks from
//! `eye` towards `target` with `up` as the upward hint; its sketch origin is
//! `target`, in world units.

use nalgebra::{Matrix3, Vector3};
use thiserror::Error;

/// A coordinate plane the sketch is drawn on; `u`, `v` are its two axes in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Plane {
    Xz,
    Xy,
    Yz,
}

/// How the sketch sees the template (the API's `View`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum View {
    Plane(Plane),
    Orthographic {
        eye: [f64; 3],
        target: [f64; 3],
        up: [f64; 3],
    },
}

impl Default for View {
    /// The sketch-fitting thesis' view: the xz plane, depth along y.
    fn default() -> Self {
        View::Plane(Plane::Xz)
    }
}

/// Why a view has no frame.
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
pub enum ViewError {
    #[error("the view has a non-finite coordinate")]
    NonFinite,
    #[error("eye and target coincide, so there is no view direction")]
    NoDirection,
    #[error("up is parallel to the view direction (or zero)")]
    UpParallel,
}

/// An orthonormal view frame: rows `r1, r2, r3` of `rotation` and the origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Rows `r1` (u), `r2` (v), `r3 = r1 × r2` (towards the viewer); det = +1.
    pub rotation: Matrix3<f64>,
    /// World point with sketch coordinates (0, 0) and depth 0.
    pub origin: Vector3<f64>,
}

/// Smallest `|d × up|` (relative to `|d| |up|`) accepted for an orthographic view.
const PARALLEL_TOL: f64 = 1e-9;

impl Frame {
    /// The frame of `view`.
    pub fn new(view: &View) -> Result<Frame, ViewError> {
        match *view {
            View::Plane(p) => {
                let (r1, r2) = match p {
                    Plane::Xz => (Vector3::x(), Vector3::z()),
                    Plane::Xy => (Vector3::x(), Vector3::y()),
                    Plane::Yz => (Vector3::y(), Vector3::z()),
                };
                Ok(Frame::from_axes(r1, r2, Vector3::zeros()))
            }
            View::Orthographic { eye, target, up } => {
                if eye.iter().chain(&target).chain(&up).any(|c| !c.is_finite()) {
                    return Err(ViewError::NonFinite);
                }
                let (eye, target, up) =
                    (Vector3::from(eye), Vector3::from(target), Vector3::from(up));
                let d = target - eye;
                let dn = d.norm();
                if !(dn > 0.0 && dn.is_finite()) {
                    return Err(ViewError::NoDirection);
                }
                let d = d / dn;
                let right = d.cross(&up);
                let un = up.norm();
                if !(un.is_finite() && right.norm() > PARALLEL_TOL * un) {
                    return Err(ViewError::UpParallel);
                }
                let r1 = right.normalize();
                let r2 = r1.cross(&d);
                Ok(Frame::from_axes(r1, r2, target))
            }
        }
    }

    /// The frame with unit, orthogonal sketch axes `r1` (u) and `r2` (v).
    fn from_axes(r1: Vector3<f64>, r2: Vector3<f64>, origin: Vector3<f64>) -> Frame {
        let r3 = r1.cross(&r2);
        Frame {
            rotation: Matrix3::from_rows(&[r1.transpose(), r2.transpose(), r3.transpose()]),
            origin,
        }
    }

    /// Camera coordinates `(u, v, depth)` of a world point.
    pub fn to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        let c = self.rotation * (Vector3::from(p) - self.origin);
        [c.x, c.y, c.z]
    }

    /// The world point with camera coordinates `c = (u, v, depth)`.
    pub fn from_camera(&self, c: [f64; 3]) -> [f64; 3] {
        let p = self.rotation.transpose() * Vector3::from(c) + self.origin;
        [p.x, p.y, p.z]
    }

    /// Sketch coordinates `(u, v)` of a world point.
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        let c = self.to_camera(p);
        [c[0], c[1]]
    }

    /// Depth of a world point (larger is nearer the viewer).
    pub fn depth(&self, p: [f64; 3]) -> f64 {
        self.to_camera(p)[2]
    }

    /// Unit vector from the viewer into the scene (`−r3`).
    pub fn view_direction(&self) -> [f64; 3] {
        let r = self.rotation;
        [-r[(2, 0)], -r[(2, 1)], -r[(2, 2)]]
    }

    /// The in-view part of a world direction `n`: `(r1·n, r2·n)`.
    pub fn project_direction(&self, n: [f64; 3]) -> [f64; 2] {
        let c = self.rotation * Vector3::from(n);
        [c.x, c.y]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn planes_pick_their_axes_and_look_along_the_free_one() {
        let p = [1.0, 2.0, 3.0];
        let cases = [
            (Plane::Xz, [1.0, 3.0], [0.0, 1.0, 0.0]),
            (Plane::Xy, [1.0, 2.0], [0.0, 0.0, -1.0]),
            (Plane::Yz, [2.0, 3.0], [-1.0, 0.0, 0.0]),
        ];
        for (plane, uv, dir) in cases {
            let f = Frame::new(&View::Plane(plane)).unwrap();
            assert!(close(&f.project(p), &uv), "{plane:?}");
            assert!(close(&f.view_direction(), &dir), "{plane:?}");
            assert!((f.rotation.determinant() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn orthographic_frame_is_a_rotation_with_u_right_and_v_up() {
        let v = View::Orthographic {
            eye: [0.0, -5.0, 0.0],
            target: [0.0, 0.0, 0.0],
            up: [0.0, 0.0, 1.0],
        };
        let f = Frame::new(&v).unwrap();
        // Looking along +y with z up is the xz plane view.
        let xz = Frame::new(&View::Plane(Plane::Xz)).unwrap();
        assert!((f.rotation - xz.rotation).norm() < 1e-12);

        let v = View::Orthographic {
            eye: [3.0, 1.0, 2.0],
            target: [0.5, -1.0, 0.25],
            up: [0.2, 0.1, 1.0],
        };
        let f = Frame::new(&v).unwrap();
        let r = f.rotation;
        assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        // The target is the sketch origin; camera coordinates round-trip.
        assert!(close(&f.to_camera([0.5, -1.0, 0.25]), &[0.0; 3]));
        let p = [0.3, 0.7, -1.1];
        assert!(close(&f.from_camera(f.to_camera(p)), &p));
        // The eye is in front of the target (positive depth); v follows up.
        assert!(f.depth([3.0, 1.0, 2.0]) > 0.0);
        assert!(f.project([0.5, -1.0, 1.25])[1] > 0.0);
    }

    #[test]
    fn degenerate_orthographic_views_are_refused() {
        let o = |eye, target, up| Frame::new(&View::Orthographic { eye, target, up });
        assert_eq!(
            o([1.0; 3], [1.0; 3], [0.0, 0.0, 1.0]),
            Err(ViewError::NoDirection)
        );
        assert_eq!(
            o([0.0; 3], [0.0, 0.0, 1.0], [0.0, 0.0, 2.0]),
            Err(ViewError::UpParallel)
        );
        assert_eq!(
            o([0.0; 3], [0.0, 1.0, 0.0], [0.0; 3]),
            Err(ViewError::UpParallel)
        );
        assert_eq!(
            o([f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]),
            Err(ViewError::NonFinite)
        );
    }
}
