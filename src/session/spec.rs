//! Typed commands (what a request asks for, before it meets a mesh) and their
//! resolution against a template's rest positions into solver constraints.
//!
//! Selectors, targets and handles mirror the HTTP contract (docs/http.md);
//! every resolution error names the request part at fault as a typed
//! [`Location`] (the HTTP layer writes it as a JSON pointer).

use serde::{Deserialize, Serialize};

use super::error::{HandlePart, Location, SelectorPart};
use super::Error;
use nalgebra::Matrix3;

use crate::deform::rotation_field::transform_rotation;
use crate::deform::{
    ConstraintError, ConstraintPart, Constraints, FreeParts, Method, Weight, Weights,
};
use crate::mesh::trimesh::storable;

/// A set of solver vertices (docs/http.md "selector").
#[derive(Debug, Clone, PartialEq)]
pub enum Selector {
    Vertices(Vec<u32>),
    Sphere { center: [f64; 3], radius: f64 },
    Box { min: [f64; 3], max: [f64; 3] },
}

/// Where the selected vertices go.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// Rest positions + t.
    Translation([f64; 3]),
    /// Column-major 4×4 matrix applied to the rest positions (homogeneous).
    Transform([f64; 16]),
    /// Absolute positions, one per selected vertex, in selection order.
    Positions(Vec<[f64; 3]>),
}

/// Which target form a handle was given with (kept in the record and shown in
/// the session summary).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(into = "&'static str", try_from = "String")]
pub enum TargetKind {
    Translation,
    Transform,
    Positions,
}

crate::names::named!(TargetKind {
    Translation => "translation",
    Transform => "transform",
    Positions => "positions",
});

/// One handle of a [`HandlesSpec`].
#[derive(Debug, Clone, PartialEq)]
pub struct HandleSpec {
    pub name: Option<String>,
    pub selector: Selector,
    pub target: Target,
}

/// `PUT /handles`: the whole handle set; `weight` `None` = hard constraints.
#[derive(Debug, Clone, PartialEq)]
pub struct HandlesSpec {
    pub handles: Vec<HandleSpec>,
    pub weight: Option<Weight>,
}

/// `POST /sessions`.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionSpec {
    pub template: String,
    pub method: Method,
    pub weights: Weights,
    pub iterations: usize,
    pub tolerance: f64,
    pub anchors: Option<Selector>,
    pub roi: Option<Selector>,
    /// What parts that nothing holds do (docs/algorithms.md §1.5).
    pub free_parts: FreeParts,
}

/// A handle resolved to solver vertices and absolute targets: what a session
/// record keeps (replaying it needs no selector and no rest geometry).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResolvedHandle {
    pub name: Option<String>,
    pub target: TargetKind,
    /// #H selected solver vertices, in selection order.
    pub vertices: Vec<u32>,
    /// #H by 3 absolute target positions.
    pub targets: Vec<[f64; 3]>,
    /// For a `transform` target: the rotation part of its matrix (rows), the
    /// rotation the `gradient` method propagates from the handle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<[[f64; 3]; 3]>,
}

impl Selector {
    /// The selected vertices of a mesh with `rest` positions (#V by 3):
    /// `Vertices` in the given order, `Sphere`/`Box` in increasing index order.
    /// `at` names the selector's parts in the request.
    pub fn resolve(
        &self,
        rest: &[[f64; 3]],
        at: impl Fn(SelectorPart) -> Location,
    ) -> Result<Vec<u32>, Error> {
        let n = rest.len();
        let picked: Vec<u32> = match self {
            Selector::Vertices(v) => {
                if v.is_empty() {
                    return Err(Error::invalid(
                        "empty-selection",
                        "the vertex list is empty",
                        at(SelectorPart::Vertices),
                    ));
                }
                // Index range: checked where the list is used (the engine's
                // `Layout::resolve` for handles, `check_anchor_list` at creation).
                return Ok(v.clone());
            }
            Selector::Sphere { center, radius } => {
                let r2 = radius * radius;
                (0..n)
                    .filter(|&i| {
                        let p = rest[i];
                        (p[0] - center[0]).powi(2)
                            + (p[1] - center[1]).powi(2)
                            + (p[2] - center[2]).powi(2)
                            <= r2
                    })
                    .map(|i| i as u32)
                    .collect()
            }
            Selector::Box { min, max } => (0..n)
                .filter(|&i| (0..3).all(|d| min[d] <= rest[i][d] && rest[i][d] <= max[d]))
                .map(|i| i as u32)
                .collect(),
        };
        if picked.is_empty() {
            let (name, part) = match self {
                Selector::Sphere { .. } => ("sphere", SelectorPart::Sphere),
                _ => ("box", SelectorPart::Box),
            };
            let why = match self {
                Selector::Box { min, max } => match (0..3).find(|&d| min[d] > max[d]) {
                    Some(d) => format!(
                        "the box is inverted (min[{d}] = {} > max[{d}] = {}) and selects no vertex",
                        min[d], max[d]
                    ),
                    None => "the box selects no vertex".to_string(),
                },
                _ => format!("the {name} selects no vertex"),
            };
            let detail = match bounding_box(rest) {
                Some((lo, hi)) => format!(
                    "{why}; the mesh's bounding box is min [{}, {}, {}], max [{}, {}, {}]",
                    lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]
                ),
                None => why,
            };
            return Err(Error::invalid("empty-selection", detail, at(part)));
        }
        Ok(picked)
    }
}

/// Componentwise (min, max) of `points`, None when there are none.
fn bounding_box(points: &[[f64; 3]]) -> Option<([f64; 3], [f64; 3])> {
    let first = *points.first()?;
    Some(points.iter().fold((first, first), |(lo, hi), p| {
        (
            std::array::from_fn(|d| lo[d].min(p[d])),
            std::array::from_fn(|d| hi[d].max(p[d])),
        )
    }))
}

impl Target {
    pub fn kind(&self) -> TargetKind {
        match self {
            Target::Translation(_) => TargetKind::Translation,
            Target::Transform(_) => TargetKind::Transform,
            Target::Positions(_) => TargetKind::Positions,
        }
    }

    /// #H by 3 absolute targets of the `selected` vertices of handle `handle`.
    pub fn resolve(
        &self,
        rest: &[[f64; 3]],
        selected: &[u32],
        handle: usize,
    ) -> Result<Vec<[f64; 3]>, Error> {
        let at = Location::Handle {
            handle,
            part: HandlePart::Target(self.kind()),
        };
        let out: Vec<[f64; 3]> = match self {
            Target::Translation(t) => selected
                .iter()
                .map(|&v| {
                    let p = rest_of(rest, v);
                    [p[0] + t[0], p[1] + t[1], p[2] + t[2]]
                })
                .collect(),
            Target::Transform(m) => selected
                .iter()
                .map(|&v| apply_column_major(m, rest_of(rest, v)))
                .collect(),
            Target::Positions(p) => {
                if p.len() != selected.len() {
                    return Err(Error::invalid(
                        "positions-count",
                        format!(
                            "{} positions for {} selected vertices (one per selected vertex)",
                            p.len(),
                            selected.len()
                        ),
                        at,
                    ));
                }
                p.clone()
            }
        };
        // Non-finite targets (a transform with w = 0) are refused by the
        // engine's `Layout::resolve`; here only what glTF cannot store.
        if out
            .iter()
            .flatten()
            .any(|c| c.is_finite() && !storable(&[*c; 3]))
        {
            return Err(Error::invalid(
                "out-of-range",
                "a target coordinate is outside the f32 range glTF stores (|x| <= 3.4e38)",
                at,
            ));
        }
        Ok(out)
    }
}

/// The rest position of `v`, or the origin for an index outside the mesh:
/// such a handle never reaches a solve, since `Layout::resolve` refuses it
/// and names it (see [`constraint_error`]).
fn rest_of(rest: &[[f64; 3]], v: u32) -> [f64; 3] {
    rest.get(v as usize).copied().unwrap_or_default()
}

/// `M · [p, 1]` for a column-major 4×4 `m`, divided by w (w = 1 for an affine
/// matrix). w = 0 gives non-finite values, caught by the caller.
fn apply_column_major(m: &[f64; 16], p: [f64; 3]) -> [f64; 3] {
    let row = |r: usize| m[r] * p[0] + m[4 + r] * p[1] + m[8 + r] * p[2] + m[12 + r];
    let w = row(3);
    if w == 1.0 {
        [row(0), row(1), row(2)]
    } else {
        [row(0) / w, row(1) / w, row(2) / w]
    }
}

/// Resolve a handle set on a mesh with `rest` positions (#V by 3), given the
/// session's resolved `anchors`. A handle on an anchored vertex is a conflict
/// (409); a vertex in several handles takes the last handle's target. Index
/// range, finite targets and the region of interest are the engine's checks
/// ([`constraint_error`] names the request part).
pub fn resolve_handles(
    rest: &[[f64; 3]],
    anchors: &[u32],
    spec: &HandlesSpec,
) -> Result<Vec<ResolvedHandle>, Error> {
    let mut anchored = vec![false; rest.len()];
    for &a in anchors {
        if let Some(x) = anchored.get_mut(a as usize) {
            *x = true;
        }
    }
    let mut out = Vec::with_capacity(spec.handles.len());
    for (i, h) in spec.handles.iter().enumerate() {
        let vertices = h.selector.resolve(rest, |part| Location::Handle {
            handle: i,
            part: HandlePart::Selector(part),
        })?;
        if let Some(&v) = vertices
            .iter()
            .find(|&&v| anchored.get(v as usize) == Some(&true))
        {
            return Err(Error::Conflict {
                kind: "handle-on-anchor",
                detail: format!(
                    "handle {i} selects vertex {v}, which is an anchor of this session"
                ),
                at: Some(Location::handle(i)),
                index: Some(v as u64),
            });
        }
        let targets = h.target.resolve(rest, &vertices, i)?;
        let rotation = match &h.target {
            Target::Transform(m) => transform_rotation(m)
                .map(|r| std::array::from_fn(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]])),
            _ => None,
        };
        out.push(ResolvedHandle {
            name: h.name.clone(),
            target: h.target.kind(),
            vertices,
            targets,
            rotation,
        });
    }
    Ok(out)
}

/// The engine's constraints for resolved anchors, ROI and handles (the
/// handles' vertices flattened in order, see [`constraint_error`]). With
/// `rotations` (the `gradient` method), the rotation groups too: the anchors
/// and every handle, each `transform` handle with its matrix's rotation, the
/// others with the identity. A session's sketch constraints are added by
/// [`SketchRecord::apply_to`](super::record::SketchRecord::apply_to).
pub fn constraints(
    anchors: &[u32],
    roi: Option<&[u32]>,
    handles: &[ResolvedHandle],
    weight: Option<Weight>,
    rotations: bool,
) -> Constraints {
    let mut groups = Vec::new();
    if rotations {
        if !anchors.is_empty() {
            groups.push((anchors.to_vec(), Matrix3::identity()));
        }
        for h in handles {
            let r = h
                .rotation
                .map_or(Matrix3::identity(), |r| Matrix3::from_fn(|i, j| r[i][j]));
            groups.push((h.vertices.clone(), r));
        }
    }
    Constraints {
        rotations: groups,
        anchors: anchors.to_vec(),
        handles: handles
            .iter()
            .flat_map(|h| h.vertices.iter().copied().zip(h.targets.iter().copied()))
            .collect(),
        handle_weight: weight,
        roi: roi.map(|r| r.to_vec()),
        projection: None,
        // The session's policy is set by the caller, from its record.
        free_parts: FreeParts::default(),
    }
}

/// Handle and position in its selection of the `k`-th entry of the flattened
/// handle list given to the engine.
fn locate(handles: &[ResolvedHandle], mut k: usize) -> (usize, usize) {
    for (i, h) in handles.iter().enumerate() {
        if k < h.vertices.len() {
            return (i, k);
        }
        k -= h.vertices.len();
    }
    (handles.len().saturating_sub(1), k)
}

/// The engine's refusal of [`constraints`] built from `handles` (resolved
/// from `spec`), as the service reports it: the request part at fault.
pub fn constraint_error(
    e: ConstraintError,
    handles: &[ResolvedHandle],
    spec: &HandlesSpec,
) -> Error {
    let detail = e.to_string();
    let target_of = |i: usize| Location::Handle {
        handle: i,
        part: HandlePart::Target(
            spec.handles
                .get(i)
                .map_or(TargetKind::Positions, |h| h.target.kind()),
        ),
    };
    match e {
        ConstraintError::IndexOutOfRange { part, index, count } => {
            let at = match part {
                ConstraintPart::Handle(k) => {
                    let (i, j) = locate(handles, k);
                    let part = match spec.handles.get(i).map(|h| &h.selector) {
                        Some(Selector::Vertices(_)) => SelectorPart::Vertex(j),
                        Some(Selector::Sphere { .. }) => SelectorPart::Sphere,
                        _ => SelectorPart::Box,
                    };
                    Location::Handle {
                        handle: i,
                        part: HandlePart::Selector(part),
                    }
                }
                ConstraintPart::Anchor(k) => Location::Anchors(SelectorPart::Vertex(k)),
                ConstraintPart::Roi(k) => Location::Roi(SelectorPart::Vertex(k)),
                ConstraintPart::Projected(_) | ConstraintPart::RotationGroup(_) => {
                    Location::Handles
                }
            };
            Error::IndexOutOfRange {
                index: index as u64,
                count,
                at,
            }
        }
        ConstraintError::NonFiniteTarget { handle } => Error::invalid(
            "non-finite",
            "the target positions are not finite",
            target_of(locate(handles, handle).0),
        ),
        ConstraintError::NonFiniteProjection { .. }
        | ConstraintError::NotAView
        | ConstraintError::NotARotation { .. } => Error::Internal(detail),
        ConstraintError::HandleOutsideRoi { handle, index } => {
            let (i, _) = locate(handles, handle);
            Error::Conflict {
                kind: "handle-outside-roi",
                detail: format!(
                    "handle {i} selects vertex {index}, which is outside this session's roi ({detail})"
                ),
                at: Some(Location::handle(i)),
                index: Some(index as u64),
            }
        }
    }
}

/// Range-check an explicit anchor or ROI vertex list of a new session.
pub fn check_vertex_list(
    selector: &Selector,
    count: usize,
    at: fn(SelectorPart) -> Location,
) -> Result<(), Error> {
    if let Selector::Vertices(list) = selector {
        crate::deform::check_indices(list, count).map_err(|(j, index)| Error::IndexOutOfRange {
            index: index as u64,
            count,
            at: at(SelectorPart::Vertex(j)),
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Vec<[f64; 3]> {
        (0..10).map(|i| [i as f64, 0.0, 0.0]).collect()
    }

    fn anchors(part: SelectorPart) -> Location {
        Location::Anchors(part)
    }

    #[test]
    fn selectors_pick_the_expected_vertices() {
        let rest = grid();
        let s = Selector::Sphere {
            center: [2.0, 0.0, 0.0],
            radius: 1.0,
        };
        assert_eq!(s.resolve(&rest, anchors).unwrap(), vec![1, 2, 3]);
        let b = Selector::Box {
            min: [6.5, -1.0, -1.0],
            max: [9.0, 1.0, 1.0],
        };
        assert_eq!(b.resolve(&rest, anchors).unwrap(), vec![7, 8, 9]);
        let v = Selector::Vertices(vec![4, 0]);
        assert_eq!(v.resolve(&rest, anchors).unwrap(), vec![4, 0]);
    }

    #[test]
    fn selector_errors_name_the_part() {
        let rest = grid();
        let in_handle = |part| Location::Handle {
            handle: 0,
            part: HandlePart::Selector(part),
        };
        match check_vertex_list(&Selector::Vertices(vec![1, 2, 10]), rest.len(), anchors) {
            Err(Error::IndexOutOfRange { index, at, .. }) => {
                assert_eq!(index, 10);
                assert_eq!(at, Location::Anchors(SelectorPart::Vertex(2)));
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            Selector::Vertices(vec![]).resolve(&rest, in_handle),
            Err(Error::Invalid {
                kind: "empty-selection",
                ..
            })
        ));
        let far = Selector::Sphere {
            center: [100.0, 0.0, 0.0],
            radius: 1.0,
        };
        match far.resolve(&rest, anchors) {
            Err(Error::Invalid { kind, at, .. }) => {
                assert_eq!(kind, "empty-selection");
                assert_eq!(at, Some(Location::Anchors(SelectorPart::Sphere)));
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn an_empty_or_inverted_box_names_the_mesh_bounds() {
        let rest = vec![[0.0, -1.0, 2.0], [3.0, 1.0, 2.5], [1.5, 0.0, 4.0]];
        let bounds = "the mesh's bounding box is min [0, -1, 2], max [3, 1, 4]";
        let cases = [
            (
                [0.0, 0.0, 5.0],
                [3.0, 1.0, 6.0],
                "the box selects no vertex; ",
            ),
            (
                [0.0, 1.0, 2.0],
                [3.0, -1.0, 4.0],
                "the box is inverted (min[1] = 1 > max[1] = -1) and selects no vertex; ",
            ),
        ];
        for (min, max, why) in cases {
            match (Selector::Box { min, max }).resolve(&rest, anchors) {
                Err(Error::Invalid { kind, detail, at }) => {
                    assert_eq!(kind, "empty-selection");
                    assert_eq!(detail, format!("{why}{bounds}"));
                    assert_eq!(at, Some(Location::Anchors(SelectorPart::Box)));
                }
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn targets_translate_transform_and_count() {
        let rest = grid();
        let t = Target::Translation([0.0, 1.0, 0.0]);
        assert_eq!(t.resolve(&rest, &[3], 0).unwrap(), vec![[3.0, 1.0, 0.0]]);
        // 90 degrees about z, column-major, plus a translation of (0, 0, 5).
        let m = [
            0.0, 1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 5.0, 1.0,
        ];
        let r = Target::Transform(m).resolve(&rest, &[2], 0).unwrap();
        assert!((r[0][0] - 0.0).abs() < 1e-12 && (r[0][1] - 2.0).abs() < 1e-12);
        assert_eq!(r[0][2], 5.0);
        let p = Target::Positions(vec![[0.0; 3]]);
        match p.resolve(&rest, &[1, 2], 4) {
            Err(Error::Invalid {
                kind: "positions-count",
                at,
                ..
            }) => assert_eq!(
                at,
                Some(Location::Handle {
                    handle: 4,
                    part: HandlePart::Target(TargetKind::Positions)
                })
            ),
            other => panic!("{other:?}"),
        }
    }

    fn handle(vertices: Vec<u32>, t: [f64; 3]) -> HandleSpec {
        HandleSpec {
            name: None,
            selector: Selector::Vertices(vertices),
            target: Target::Translation(t),
        }
    }

    #[test]
    fn a_handle_on_an_anchor_conflicts() {
        let rest = grid();
        let spec = HandlesSpec {
            handles: vec![handle(vec![3], [0.0; 3]), handle(vec![0], [1.0, 0.0, 0.0])],
            weight: None,
        };
        assert!(matches!(
            resolve_handles(&rest, &[0], &spec),
            Err(Error::Conflict {
                kind: "handle-on-anchor",
                index: Some(0),
                at: Some(Location::Handle { handle: 1, .. }),
                ..
            })
        ));
    }

    #[test]
    fn engine_refusals_name_the_handle_part() {
        let mesh = strip();
        let rest = &mesh.positions;
        let topology = crate::mesh::Topology::build(&mesh);
        let spec = HandlesSpec {
            handles: vec![
                handle(vec![1, 2], [1.0, 0.0, 0.0]),
                handle(vec![3, 40, 4], [0.0, 5.0, 0.0]),
            ],
            weight: None,
        };
        let r = resolve_handles(rest, &[], &spec).unwrap();
        let e = crate::deform::Layout::resolve(
            rest,
            &topology,
            &constraints(&[], None, &r, None, false),
        )
        .unwrap_err();
        match constraint_error(e, &r, &spec) {
            Error::IndexOutOfRange { index: 40, at, .. } => assert_eq!(
                at,
                Location::Handle {
                    handle: 1,
                    part: HandlePart::Selector(SelectorPart::Vertex(1))
                }
            ),
            other => panic!("{other:?}"),
        }
        let c = constraints(&[], Some(&[0, 1, 2, 5, 6, 7]), &r[..1], None, false);
        assert!(crate::deform::Layout::resolve(rest, &topology, &c).is_ok());
        let r2 = resolve_handles(
            rest,
            &[],
            &HandlesSpec {
                handles: spec.handles[..1].to_vec(),
                weight: None,
            },
        )
        .unwrap();
        let c = constraints(&[], Some(&[0, 1, 5, 6]), &r2, None, false);
        let e = crate::deform::Layout::resolve(rest, &topology, &c).unwrap_err();
        assert!(matches!(
            constraint_error(e, &r2, &spec),
            Error::Conflict {
                kind: "handle-outside-roi",
                index: Some(2),
                at: Some(Location::Handle { handle: 0, .. }),
                ..
            }
        ));
    }

    #[test]
    fn a_singular_transform_is_refused_at_its_target() {
        let mesh = strip();
        let rest = &mesh.positions;
        let topology = crate::mesh::Topology::build(&mesh);
        let mut singular = [0.0; 16];
        singular[0] = 1.0;
        let spec = HandlesSpec {
            handles: vec![
                handle(vec![1], [0.0; 3]),
                HandleSpec {
                    name: None,
                    selector: Selector::Vertices(vec![2]),
                    target: Target::Transform(singular),
                },
            ],
            weight: None,
        };
        let r = resolve_handles(rest, &[], &spec).unwrap();
        let e = crate::deform::Layout::resolve(
            rest,
            &topology,
            &constraints(&[], None, &r, None, false),
        )
        .unwrap_err();
        match constraint_error(e, &r, &spec) {
            Error::Invalid {
                kind: "non-finite",
                at,
                ..
            } => assert_eq!(
                at,
                Some(Location::Handle {
                    handle: 1,
                    part: HandlePart::Target(TargetKind::Transform)
                })
            ),
            other => panic!("{other:?}"),
        }
    }

    /// A 5 by 2 vertex strip of triangles in the z = 0 plane (vertex i at (i mod 5, i div 5, 0)).
    fn strip() -> crate::mesh::TriMesh {
        let p = (0..10)
            .map(|i| [(i % 5) as f64, (i / 5) as f64, 0.0])
            .collect();
        let t = (0..4u32)
            .flat_map(|i| [[i, i + 1, i + 6], [i, i + 6, i + 5]])
            .collect();
        crate::mesh::TriMesh::new(p, t).unwrap()
    }

    #[test]
    fn a_vertex_in_two_handles_takes_the_last_target() {
        let mesh = strip();
        let rest = &mesh.positions;
        let spec = HandlesSpec {
            handles: vec![
                handle(vec![1, 2], [1.0, 0.0, 0.0]),
                handle(vec![2, 3], [0.0, 5.0, 0.0]),
            ],
            weight: None,
        };
        let r = resolve_handles(rest, &[9], &spec).unwrap();
        let c = constraints(&[9], None, &r, None, false);
        let topology = crate::mesh::Topology::build(&mesh);
        let layout = crate::deform::Layout::resolve(rest, &topology, &c).unwrap();
        let target = |v: usize| layout.prescribed().find(|&(u, _)| u == v).unwrap().1;
        assert_eq!(target(1), [2.0, 0.0, 0.0]);
        // Vertex 2 is in both handles: the second one's target wins.
        assert_eq!(target(2), [2.0, 5.0, 0.0]);
        assert_eq!(target(3), [3.0, 5.0, 0.0]);
        assert_eq!(target(9), rest[9]);
    }
}
