//! Anchor rotations from normals (docs/algorithms.md §5.4.1–3; the
//! sketch-fitting thesis eq. 4.5/4.6 and §4.1.2; Popa, Julius & Sheffer
//! 2006's anchor facets): where a sketch stroke says a surface point should
//! face, as a rotation for the [`rotation_field`](crate::deform::rotation_field).
//!
//! Per corresponding vertex:
//! 1. its *anchor facet*: the incident face whose normal, projected into the
//!    view, points most nearly along the 2D sketch normal;
//! 2. the *augmented sketch normal*: the sketch gives the two in-view
//!    components, the facet normal lends its depth component, then it is
//!    normalised (the thesis found a zero depth worse);
//! 3. the *anchor rotation* `T_a`, the smallest rotation with
//!    `T_a N_model = N_sketch`. (The thesis prints the transpose of the
//!    Rodrigues matrix R(N_s × N_m, θ), which is this rotation; it omits
//!    normalising the normals and the axis, done here.)
//!
//! The view is a rotation whose rows are the sketch's u axis, v axis and the
//! direction towards the viewer (`crate::sketch::Frame::rotation`); the
//! thesis' xz sketch is rows `x, z, −y`.

use nalgebra::{Matrix3, Rotation3, Unit, Vector2, Vector3};
use thiserror::Error;

use crate::mesh::{Topology, TriMesh};

/// `|N_model × N_sketch|` below which the normals count as parallel or
/// antiparallel.
pub const PARALLEL_TOLERANCE: f64 = 1e-12;

/// Why an anchor rotation could not be formed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum AnchorError {
    #[error("a normal is zero or not finite")]
    BadNormal,
    #[error("vertex index {index} is out of range (the mesh has {count} vertices)")]
    IndexOutOfRange { index: u32, count: usize },
    #[error("vertex {vertex} has no incident face whose normal is visible in the view")]
    NoFacet { vertex: u32 },
}

/// The smallest rotation taking `n_model` to `n_sketch` (both normalised
/// first): axis `N_m × N_s`, angle `atan2(|N_m × N_s|, N_m · N_s)` (thesis
/// eq. 4.5/4.6). Parallel normals give the identity; antiparallel ones the
/// rotation by π about an axis perpendicular to `n_model`.
pub fn anchor_rotation(
    n_model: &Vector3<f64>,
    n_sketch: &Vector3<f64>,
) -> Result<Matrix3<f64>, AnchorError> {
    let unit = |v: &Vector3<f64>| {
        v.iter()
            .all(|x| x.is_finite())
            .then(|| v.try_normalize(0.0))
            .flatten()
            .ok_or(AnchorError::BadNormal)
    };
    let (a, b) = (unit(n_model)?, unit(n_sketch)?);
    let axis = a.cross(&b);
    let (s, c) = (axis.norm(), a.dot(&b));
    if s > PARALLEL_TOLERANCE {
        return Ok(
            Rotation3::from_axis_angle(&Unit::new_unchecked(axis / s), s.atan2(c)).into_inner(),
        );
    }
    if c > 0.0 {
        return Ok(Matrix3::identity());
    }
    // Antiparallel: π about the unit axis ⊥ a built from its smallest component.
    let i = (0..3)
        .min_by(|&i, &j| a[i].abs().total_cmp(&a[j].abs()))
        .unwrap_or(0);
    let perp = a.cross(&Vector3::ith(i, 1.0)).normalize();
    Ok(Rotation3::from_axis_angle(&Unit::new_unchecked(perp), std::f64::consts::PI).into_inner())
}

/// The thesis' augmented sketch normal in a view (§4.1.2, generalised from
/// the xz plane): in view coordinates `(s_u, s_v, (V n_model)_depth)` with
/// `s` the unit 2D sketch normal, back in world coordinates and normalised.
/// `view` (3 by 3) is a rotation, rows u, v, towards the viewer.
pub fn augmented_sketch_normal(
    view: &Matrix3<f64>,
    sketch_normal: [f64; 2],
    n_model: &Vector3<f64>,
) -> Result<Vector3<f64>, AnchorError> {
    let s = Vector2::from(sketch_normal);
    if !(s.iter().all(|x| x.is_finite()) && n_model.iter().all(|x| x.is_finite())) {
        return Err(AnchorError::BadNormal);
    }
    let s = s.try_normalize(0.0).ok_or(AnchorError::BadNormal)?;
    let nm = n_model.try_normalize(0.0).ok_or(AnchorError::BadNormal)?;
    let depth = (view * nm).z;
    (view.transpose() * Vector3::new(s.x, s.y, depth))
        .try_normalize(0.0)
        .ok_or(AnchorError::BadNormal)
}

/// The anchor facet of `vertex`: among its incident faces with a non-zero
/// normal whose projection into the view is not edge-on, the one whose
/// projected unit normal has the largest dot product with the unit sketch
/// normal (the lowest face index on ties).
pub fn anchor_facet(
    mesh: &TriMesh,
    topology: &Topology,
    vertex: u32,
    view: &Matrix3<f64>,
    sketch_normal: [f64; 2],
) -> Result<usize, AnchorError> {
    let n = mesh.positions.len();
    if vertex as usize >= n {
        return Err(AnchorError::IndexOutOfRange {
            index: vertex,
            count: n,
        });
    }
    let s = Vector2::from(sketch_normal);
    let s = s
        .iter()
        .all(|x| x.is_finite())
        .then(|| s.try_normalize(0.0))
        .flatten()
        .ok_or(AnchorError::BadNormal)?;
    let mut best: Option<(usize, f64)> = None;
    for &f in topology.faces_of(vertex as usize) {
        let Some(nf) = face_normal(mesh, f as usize) else {
            continue;
        };
        let c = view * nf;
        let Some(p) = Vector2::new(c.x, c.y).try_normalize(PARALLEL_TOLERANCE) else {
            continue;
        };
        let score = p.dot(&s);
        if best.is_none_or(|(_, b)| score > b) {
            best = Some((f as usize, score));
        }
    }
    best.map(|(f, _)| f).ok_or(AnchorError::NoFacet { vertex })
}

/// Unit normal of face `f`, `None` when it has no area or a bad index.
fn face_normal(mesh: &TriMesh, f: usize) -> Option<Vector3<f64>> {
    let t = mesh.triangles.get(f)?;
    let p = |i: usize| mesh.positions.get(t[i] as usize).map(|q| Vector3::from(*q));
    let (a, b, c) = (p(0)?, p(1)?, p(2)?);
    let cr = (b - a).cross(&(c - a));
    cr.iter()
        .all(|x| x.is_finite())
        .then(|| cr.try_normalize(0.0))
        .flatten()
}

/// One sketch anchor: facet, normals and rotation.
#[derive(Debug, Clone, PartialEq)]
pub struct SketchAnchor {
    /// The anchor facet (face index).
    pub facet: usize,
    /// Its unit rest normal.
    pub model_normal: Vector3<f64>,
    /// The augmented, normalised sketch normal.
    pub sketch_normal: Vector3<f64>,
    /// `T_a` with `T_a model_normal = sketch_normal`.
    pub rotation: Matrix3<f64>,
}

/// Steps 1–3 for one corresponding vertex and its 2D sketch normal.
pub fn sketch_anchor(
    mesh: &TriMesh,
    topology: &Topology,
    vertex: u32,
    view: &Matrix3<f64>,
    sketch_normal: [f64; 2],
) -> Result<SketchAnchor, AnchorError> {
    let facet = anchor_facet(mesh, topology, vertex, view, sketch_normal)?;
    let model_normal = face_normal(mesh, facet).ok_or(AnchorError::NoFacet { vertex })?;
    let sketch = augmented_sketch_normal(view, sketch_normal, &model_normal)?;
    Ok(SketchAnchor {
        facet,
        rotation: anchor_rotation(&model_normal, &sketch)?,
        model_normal,
        sketch_normal: sketch,
    })
}
