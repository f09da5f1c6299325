//! Constraints of a deformation and their resolution into the solver's
//! known / soft / free unknowns.
//!
//! - *anchors* stay at their rest positions;
//! - *handles* go to target positions, hard (exact, eliminated) by default or
//!   soft (a diagonal weight) when a [`Weight`] is given;
//! - a *region of interest*: vertices outside it are fixed at rest and drop out
//!   of the system (a handle outside it is an error);
//! - *projection constraints* ([`Projection`], docs/algorithms.md §8): sketch
//!   points in one view that pull the two in-view coordinates of a vertex
//!   towards a 2D target with a weight, leaving its depth free. Methods solve
//!   them in the view's frame, where they touch single coordinates (§8.3),
//!   with a small gauge on the depth of the projected vertices (§5.5) so a
//!   part whose depth nothing else decides stays where it is.
//!
//! [`Layout::resolve`] is the one place where constraints are checked (index
//! ranges, finite targets, handles inside the ROI); its errors name the entry
//! at fault by its position in [`Constraints`]. A weight is valid by
//! construction ([`Weight::new`]).
//!
//! Policy for parts with nothing to hold them: a connected component that has no
//! anchor, no handle, no projected point and no vertex outside the ROI would
//! make the system singular (translation null space, docs/algorithms.md §1.4).
//! Such a component is eliminated at rest in the system: all its vertices are
//! known. What it does in the answer is [`Constraints::free_parts`]: by default
//! ([`FreeParts::Follow`]) it moves rigidly with the held geometry nearest to
//! it after the solve ([`crate::deform::follow`], §1.5), with
//! [`FreeParts::Rest`] it stays at rest. Unreferenced vertices never move.

use std::sync::atomic::{AtomicU64, Ordering};

use faer::Mat;
use nalgebra::{Matrix3, Vector3};
use thiserror::Error;

use crate::mesh::{Connectivity, Topology};

/// A soft-handle weight: a finite number `> 0`.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct Weight(f64);

impl Weight {
    /// `Some` for a finite `w > 0`, `None` otherwise (NaN, ±∞, 0, negative).
    pub fn new(w: f64) -> Option<Weight> {
        (w.is_finite() && w > 0.0).then_some(Weight(w))
    }

    pub fn get(self) -> f64 {
        self.0
    }
}

/// What a connected component that nothing holds does (see the module
/// documentation). Named like [`Method`](crate::deform::Method) in requests
/// and records.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(into = "&'static str", try_from = "String")]
pub enum FreeParts {
    /// Move rigidly with the nearest held geometry (docs/algorithms.md §1.5).
    #[default]
    Follow,
    /// Stay at rest.
    Rest,
}

crate::names::named!(FreeParts {
    Follow => "follow",
    Rest => "rest",
});

/// What the caller asks for, in solver vertex indices.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Constraints {
    /// Vertices fixed at their rest positions.
    pub anchors: Vec<u32>,
    /// (vertex, target position). A vertex listed twice takes the last target.
    pub handles: Vec<(u32, [f64; 3])>,
    /// `None`: hard handles. `Some(w)`: soft handles with weight `w`.
    pub handle_weight: Option<Weight>,
    /// `None`: every vertex may move. `Some(set)`: only these may.
    pub roi: Option<Vec<u32>>,
    /// Sketch constraints in one view, if any.
    pub projection: Option<Projection>,
    /// Groups of vertices with a known rotation, from which the `gradient`
    /// method propagates its per-face target rotations (docs/algorithms.md
    /// §5.4; other methods ignore them). Empty: identity targets.
    pub rotations: Vec<RotationGroup>,
    /// What components that nothing holds do: follow the held geometry
    /// around them (the default) or stay at rest.
    pub free_parts: FreeParts,
}

/// A group of vertices with a known rotation (see [`Constraints::rotations`]).
pub type RotationGroup = (Vec<u32>, Matrix3<f64>);

/// Sketch constraints in one view (docs/algorithms.md §8.1): each point pulls
/// the two in-view coordinates `(r1·(p − o), r2·(p − o))` of a vertex towards
/// a 2D target, with energy `w ((r1·(p − o) − u)² + (r2·(p − o) − v)²)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Projection {
    /// Rows `r1` (u), `r2` (v) and `r3 = r1 × r2` of the view: a rotation.
    pub axes: [[f64; 3]; 3],
    /// The world point whose sketch coordinates are (0, 0).
    pub origin: [f64; 3],
    /// (vertex, target (u, v), weight). A vertex listed twice takes its last
    /// entry; a point on a vertex that is held (anchor, hard handle, outside
    /// the ROI) has no effect.
    pub points: Vec<(u32, [f64; 2], Weight)>,
}

/// An entry of [`Constraints`]: its list and its position in that list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConstraintPart {
    /// `anchors[k]`.
    Anchor(usize),
    /// `roi[k]`.
    Roi(usize),
    /// `handles[k]`.
    Handle(usize),
    /// `projection.points[k]`.
    Projected(usize),
    /// A vertex of `rotations[k]`.
    RotationGroup(usize),
}

impl std::fmt::Display for ConstraintPart {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ConstraintPart::Anchor(k) => write!(f, "anchor {k}"),
            ConstraintPart::Roi(k) => write!(f, "roi entry {k}"),
            ConstraintPart::Handle(k) => write!(f, "handle {k}"),
            ConstraintPart::Projected(k) => write!(f, "projected point {k}"),
            ConstraintPart::RotationGroup(k) => write!(f, "rotation group {k}"),
        }
    }
}

/// Why constraints were refused; each names the entry at fault.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ConstraintError {
    #[error("{part}: vertex index {index} is out of range (the mesh has {count} vertices)")]
    IndexOutOfRange {
        part: ConstraintPart,
        index: u32,
        count: usize,
    },
    #[error("handle {handle}: the target is not finite")]
    NonFiniteTarget { handle: usize },
    #[error("handle {handle}: vertex {index} is outside the region of interest")]
    HandleOutsideRoi { handle: usize, index: u32 },
    #[error("projected point {point}: the target is not finite")]
    NonFiniteProjection { point: usize },
    #[error("the projection's axes are not a rotation or its origin is not finite")]
    NotAView,
    #[error("rotation group {group}: the matrix is not a rotation")]
    NotARotation { group: usize },
}

/// Relative tolerance of the projection axes' orthonormality.
const AXES_TOL: f64 = 1e-9;

/// The first entry of `list` that is not a vertex index below `count`, as
/// (position in `list`, index). The range check [`Layout::resolve`] applies to
/// anchors and ROI, for callers that check such a list on its own.
pub fn check_indices(list: &[u32], count: usize) -> Result<(), (usize, u32)> {
    match list.iter().position(|&i| i as usize >= count) {
        Some(k) => Err((k, list[k])),
        None => Ok(()),
    }
}

/// Role of each vertex in the system.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Role {
    Free,
    /// Fixed at rest in the system: anchor, outside the ROI, unreferenced, or
    /// in a component with no constraint (which may then follow the held
    /// geometry after the solve, [`Layout::following`]).
    Rest,
    /// Hard handle: eliminated, equal to its target.
    Hard,
    /// Soft handle with a weight.
    Soft,
}

/// What decides the factorization: the vertex count, the known set and the
/// soft weights. Weights are finite and positive ([`Weight`]), so `==` on
/// them is exact equality.
#[derive(Debug, Clone, PartialEq)]
pub struct LayoutKey {
    vertices: usize,
    /// Sorted vertices with prescribed positions (rest or hard target).
    known: Vec<usize>,
    /// (vertex, weight) of the soft handles, sorted by vertex.
    soft: Vec<(usize, f64)>,
    /// Bits of the projection's axes, when there is one.
    view: Option<[u64; 9]>,
    /// (vertex, weight) of the projected points, sorted by vertex.
    projected: Vec<(usize, f64)>,
    /// Vertices whose depth is gauged.
    gauged: Vec<usize>,
}

/// A [`Projection`] resolved: the view and the points on vertices that may move.
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectedLayout {
    axes: Matrix3<f64>,
    /// `R o`: camera coordinates of the origin.
    offset: Vector3<f64>,
    /// #P (vertex, weight), sorted by vertex, free or soft vertices only.
    points: Vec<(usize, f64)>,
    /// #P targets (u, v), aligned with `points`.
    targets: Vec<[f64; 2]>,
    /// One projected vertex per component that nothing but projected points
    /// holds: its depth is gauged.
    gauge: Vec<usize>,
    /// Per entry of `gauge`: the projected vertices of its component, in
    /// vertex order (`gauge` is their first).
    gauge_groups: Vec<Vec<usize>>,
}

impl ProjectedLayout {
    /// The view rotation `R` (rows `r1`, `r2`, `r3`): camera coordinates are `R p`.
    pub fn axes(&self) -> &Matrix3<f64> {
        &self.axes
    }

    /// #P (vertex, weight) of the projected points, sorted by vertex.
    pub fn points(&self) -> &[(usize, f64)] {
        &self.points
    }

    /// #P targets (u, v) in sketch coordinates.
    pub fn targets(&self) -> &[[f64; 2]] {
        &self.targets
    }

    /// Vertices whose depth is gauged: one per component that nothing but
    /// projected points holds. A single vertex fixes the component's depth
    /// translation, the null space of every method's depth system, without
    /// biasing the shape (docs/algorithms.md §5.5).
    pub fn gauge(&self) -> &[usize] {
        &self.gauge
    }

    /// The gauge of a system that eliminates the sorted `eliminated`
    /// vertices (a method's vertices without energy): per component of
    /// [`gauge`](Self::gauge), its first projected vertex that stays an
    /// unknown, so that the gauge holds the component (none when every
    /// projected vertex of the component is eliminated). Equals `gauge()`
    /// when no gauged vertex is eliminated.
    pub fn gauge_avoiding(&self, eliminated: &[usize]) -> Vec<usize> {
        self.gauge_groups
            .iter()
            .filter_map(|g| {
                g.iter()
                    .copied()
                    .find(|v| eliminated.binary_search(v).is_err())
            })
            .collect()
    }

    /// Target `d` (0: u, 1: v) of point `k` as a camera coordinate of `R p`.
    pub fn camera_target(&self, k: usize, d: usize) -> f64 {
        self.targets[k][d] + self.offset[d]
    }

    /// Sketch coordinates of a world point.
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        let c = self.axes * Vector3::from(p);
        [c.x - self.offset.x, c.y - self.offset.y]
    }

    /// Depth (camera coordinate 2 of `R p`) of a world point.
    pub fn depth(&self, p: [f64; 3]) -> f64 {
        self.axes.row(2).dot(&Vector3::from(p).transpose())
    }

    /// In-view distance of point `k`'s vertex at `p` from its target.
    fn error(&self, k: usize, p: [f64; 3]) -> f64 {
        let [u, v] = self.project(p);
        let t = self.targets[k];
        ((u - t[0]).powi(2) + (v - t[1]).powi(2)).sqrt()
    }

    /// Check `pr` on a mesh of `n` vertices: for each vertex, the entry of
    /// `pr.points` that applies to it (the last one naming it), if any.
    fn entries(pr: &Projection, n: usize) -> Result<Vec<Option<usize>>, ConstraintError> {
        let axes = Matrix3::from_fn(|r, c| pr.axes[r][c]);
        let orthonormal = (axes * axes.transpose() - Matrix3::identity()).norm() <= AXES_TOL;
        let origin = Vector3::from(pr.origin);
        if !(axes.iter().all(|x| x.is_finite())
            && orthonormal
            && axes.determinant() > 0.0
            && origin.iter().all(|x| x.is_finite()))
        {
            return Err(ConstraintError::NotAView);
        }
        let mut last = vec![None; n];
        for (k, &(v, t, _)) in pr.points.iter().enumerate() {
            if v as usize >= n {
                return Err(ConstraintError::IndexOutOfRange {
                    part: ConstraintPart::Projected(k),
                    index: v,
                    count: n,
                });
            }
            if t.iter().any(|x| !x.is_finite()) {
                return Err(ConstraintError::NonFiniteProjection { point: k });
            }
            last[v as usize] = Some(k);
        }
        Ok(last)
    }

    /// The points of `pr` (per vertex: `entries`) on vertices whose final
    /// role lets them move.
    fn new(
        pr: &Projection,
        entries: &[Option<usize>],
        roles: &[Role],
        gauge_groups: Vec<Vec<usize>>,
    ) -> (ProjectedLayout, [u64; 9]) {
        let axes = Matrix3::from_fn(|r, c| pr.axes[r][c]);
        let mut points = Vec::new();
        let mut targets = Vec::new();
        for (v, k) in entries.iter().enumerate() {
            if let (Some(k), Role::Free | Role::Soft) = (k, roles[v]) {
                points.push((v, pr.points[*k].2.get()));
                targets.push(pr.points[*k].1);
            }
        }
        let mut bits = [0u64; 9];
        for (b, x) in bits.iter_mut().zip(axes.transpose().iter()) {
            *b = x.to_bits();
        }
        (
            ProjectedLayout {
                offset: axes * Vector3::from(pr.origin),
                axes,
                points,
                targets,
                gauge: gauge_groups.iter().map(|g| g[0]).collect(),
                gauge_groups,
            },
            bits,
        )
    }
}

/// Source of [`Layout::stamp`]s: every factorization takes a new number.
static STAMPS: AtomicU64 = AtomicU64::new(1);

/// A number no factorization has had before (never 0).
pub(crate) fn new_stamp() -> u64 {
    STAMPS.fetch_add(1, Ordering::Relaxed)
}

/// Constraints resolved per vertex.
///
/// The [`key`](Layout::key) (known set and soft weights) decides the system
/// matrix and is built once, here; `known_values` and `soft_targets` only
/// enter the right-hand side. Two layouts with equal keys share one
/// factorization. Fields are read through accessors so that the key always
/// describes the layout.
#[derive(Debug, Clone)]
pub struct Layout {
    roles: Vec<Role>,
    key: LayoutKey,
    /// #K by 3 positions of `key.known`.
    known_values: Mat<f64>,
    /// #S by 3 targets of `key.soft`.
    soft_targets: Mat<f64>,
    components_at_rest: usize,
    /// Components nothing holds that follow the held geometry, sorted
    /// (empty with [`FreeParts::Rest`] or when no component is held).
    following_components: Vec<usize>,
    /// Their vertices, sorted: eliminated at rest, placed after the solve.
    following: Vec<usize>,
    projection: Option<ProjectedLayout>,
    /// The constraints' rotation groups (right-hand side only).
    rotations: Vec<RotationGroup>,
    /// The factorization (see [`new_stamp`]) this layout was found to fit
    /// when it was resolved by a `Deformer`; 0 when unknown.
    stamp: u64,
}

impl Layout {
    /// Resolve `c` on a mesh with `rest` positions (#V by 3) and `topology`.
    ///
    /// Errors: an anchor, ROI or handle index `>= #V`, a non-finite handle
    /// target, a handle outside the ROI; each names its entry.
    pub fn resolve(
        rest: &[[f64; 3]],
        topology: &Topology,
        c: &Constraints,
    ) -> Result<Layout, ConstraintError> {
        Layout::resolve_by(rest, topology, Connectivity::Vertex, c)
    }

    /// [`resolve`](Self::resolve) with "part" (for the policy on parts
    /// nothing holds) meaning the parts of `topology` under `parts`: lse
    /// takes pieces joined at a single vertex as parts of their own, since
    /// each has its own similarity (docs/algorithms.md §3.6).
    pub fn resolve_by(
        rest: &[[f64; 3]],
        topology: &Topology,
        parts: Connectivity,
        c: &Constraints,
    ) -> Result<Layout, ConstraintError> {
        let n = rest.len();
        let out_of_range = |part: fn(usize) -> ConstraintPart| {
            move |(k, index)| ConstraintError::IndexOutOfRange {
                part: part(k),
                index,
                count: n,
            }
        };
        let mut roles = vec![Role::Free; n];
        let mut target = vec![[0.0; 3]; n];
        let mut inside_roi = None;
        if let Some(roi) = &c.roi {
            check_indices(roi, n).map_err(out_of_range(ConstraintPart::Roi))?;
            let mut inside = vec![false; n];
            for &i in roi {
                inside[i as usize] = true;
            }
            for (r, &ins) in roles.iter_mut().zip(&inside) {
                if !ins {
                    *r = Role::Rest;
                }
            }
            inside_roi = Some(inside);
        }
        check_indices(&c.anchors, n).map_err(out_of_range(ConstraintPart::Anchor))?;
        for &a in &c.anchors {
            roles[a as usize] = Role::Rest;
        }
        let handle_role = if c.handle_weight.is_some() {
            Role::Soft
        } else {
            Role::Hard
        };
        for (h, &(v, t)) in c.handles.iter().enumerate() {
            if v as usize >= n {
                return Err(out_of_range(ConstraintPart::Handle)((h, v)));
            }
            if inside_roi
                .as_ref()
                .is_some_and(|inside| !inside[v as usize])
            {
                return Err(ConstraintError::HandleOutsideRoi {
                    handle: h,
                    index: v,
                });
            }
            if t.iter().any(|x| !x.is_finite()) {
                return Err(ConstraintError::NonFiniteTarget { handle: h });
            }
            roles[v as usize] = handle_role;
            target[v as usize] = t;
        }
        for (g, (set, r)) in c.rotations.iter().enumerate() {
            check_indices(set, n).map_err(out_of_range(ConstraintPart::RotationGroup))?;
            if !crate::deform::rotation_field::is_rotation(r) {
                return Err(ConstraintError::NotARotation { group: g });
            }
        }
        let projected = c
            .projection
            .as_ref()
            .map(|p| ProjectedLayout::entries(p, n).map(|e| (p, e)))
            .transpose()?;
        // Unreferenced vertices and components with nothing holding them
        // stay at rest; a projected point holds its component (its depth is
        // gauged).
        let ncomp = topology.part_count(parts);
        let mut held = vec![false; ncomp];
        // Per component: its free projected vertices, in vertex order.
        let mut pulled_in: Vec<Vec<usize>> = vec![Vec::new(); ncomp];
        for (v, r) in roles.iter().enumerate() {
            if let Some(comp) = topology.part_of(parts, v) {
                let pulled = projected
                    .as_ref()
                    .is_some_and(|(_, e)| e[v].is_some() && *r == Role::Free);
                if *r != Role::Free {
                    held[comp] = true;
                } else if pulled {
                    pulled_in[comp].push(v);
                }
            }
        }
        // Components held by projected points only, gauged at their first.
        let mut gauge_groups: Vec<Vec<usize>> = pulled_in
            .into_iter()
            .zip(&held)
            .filter(|(g, &h)| !h && !g.is_empty())
            .map(|(g, _)| g)
            .collect();
        gauge_groups.sort_unstable_by_key(|g| g[0]);
        for g in &gauge_groups {
            if let Some(comp) = topology.part_of(parts, g[0]) {
                held[comp] = true;
            }
        }
        for (v, r) in roles.iter_mut().enumerate() {
            match topology.part_of(parts, v) {
                None => *r = Role::Rest,
                Some(comp) if !held[comp] => *r = Role::Rest,
                _ => {}
            }
        }
        let free: Vec<usize> = (0..ncomp).filter(|&k| !held[k]).collect();
        // Free components follow when asked to and when there is held
        // geometry to follow.
        let follow = c.free_parts == FreeParts::Follow && !free.is_empty() && free.len() < ncomp;
        let (components_at_rest, following_components, following) = if follow {
            let following = (0..n)
                .filter(|&v| topology.part_of(parts, v).is_some_and(|k| !held[k]))
                .collect();
            (0, free, following)
        } else {
            (free.len(), Vec::new(), Vec::new())
        };

        let weight = c.handle_weight.map_or(1.0, Weight::get);
        let mut known = Vec::new();
        let mut soft = Vec::new();
        for (v, r) in roles.iter().enumerate() {
            match r {
                Role::Rest | Role::Hard => known.push(v),
                Role::Soft => soft.push((v, weight)),
                Role::Free => {}
            }
        }
        let known_values = Mat::from_fn(known.len(), 3, |i, d| {
            let v = known[i];
            if roles[v] == Role::Hard {
                target[v][d]
            } else {
                rest[v][d]
            }
        });
        let soft_targets = Mat::from_fn(soft.len(), 3, |i, d| target[soft[i].0][d]);
        let (projection, view) = match projected {
            Some((p, entries)) => {
                let (pl, bits) = ProjectedLayout::new(p, &entries, &roles, gauge_groups);
                (Some(pl), Some(bits))
            }
            None => (None, None),
        };
        Ok(Layout {
            key: LayoutKey {
                vertices: n,
                known,
                soft,
                view,
                projected: projection
                    .as_ref()
                    .map_or_else(Vec::new, |p| p.points.clone()),
                gauged: projection
                    .as_ref()
                    .map_or_else(Vec::new, |p| p.gauge.clone()),
            },
            roles,
            known_values,
            soft_targets,
            components_at_rest,
            following_components,
            following,
            projection,
            rotations: c.rotations.clone(),
            stamp: 0,
        })
    }

    /// The part of the layout that decides the system matrix.
    pub fn key(&self) -> &LayoutKey {
        &self.key
    }

    /// #V roles, one per vertex.
    pub fn roles(&self) -> &[Role] {
        &self.roles
    }

    /// Number of vertices (#V) the layout was resolved for.
    pub fn vertex_count(&self) -> usize {
        self.key.vertices
    }

    /// Sorted vertices with prescribed positions (#K: rest or hard target).
    pub fn known(&self) -> &[usize] {
        &self.key.known
    }

    /// #K by 3 positions of [`known`](Self::known).
    pub fn known_values(&self) -> &Mat<f64> {
        &self.known_values
    }

    /// (vertex, weight) of the #S soft handles, sorted by vertex.
    pub fn soft(&self) -> &[(usize, f64)] {
        &self.key.soft
    }

    /// #S by 3 targets of [`soft`](Self::soft).
    pub fn soft_targets(&self) -> &Mat<f64> {
        &self.soft_targets
    }

    /// Number of components that stay at rest because nothing holds them
    /// (with [`FreeParts::Rest`], or when no component is held at all).
    pub fn components_at_rest(&self) -> usize {
        self.components_at_rest
    }

    /// Components nothing holds that follow the held geometry after the
    /// solve (docs/algorithms.md §1.5), sorted; empty when none does.
    pub fn following_components(&self) -> &[usize] {
        &self.following_components
    }

    /// The vertices of [`following_components`](Self::following_components),
    /// sorted. They are known (at rest) in the system but not prescribed:
    /// [`prescribed`](Self::prescribed) and [`max_error`](Self::max_error)
    /// leave them out.
    pub fn following(&self) -> &[usize] {
        &self.following
    }

    /// The rotation groups of the constraints (used by `gradient`).
    pub fn rotations(&self) -> &[RotationGroup] {
        &self.rotations
    }

    /// The projection constraints that apply, if any.
    pub fn projection(&self) -> Option<&ProjectedLayout> {
        self.projection.as_ref()
    }

    pub(crate) fn stamp(&self) -> u64 {
        self.stamp
    }

    pub(crate) fn set_stamp(&mut self, stamp: u64) {
        self.stamp = stamp;
    }

    /// The position each constrained vertex must reach: (vertex, target) for
    /// hard and soft handles and for vertices held at rest (not those that
    /// follow, [`following`](Self::following)).
    pub fn prescribed(&self) -> impl Iterator<Item = (usize, [f64; 3])> + '_ {
        let row = |m: &Mat<f64>, i: usize| [m[(i, 0)], m[(i, 1)], m[(i, 2)]];
        let following = &self.following;
        let known = self
            .key
            .known
            .iter()
            .enumerate()
            .filter(move |(_, v)| following.is_empty() || following.binary_search(v).is_err());
        let soft = self.key.soft.iter().enumerate();
        known
            .map(move |(i, &v)| (v, row(&self.known_values, i)))
            .chain(soft.map(move |(i, &(v, _))| (v, row(&self.soft_targets, i))))
    }

    /// Largest distance between a constrained vertex and its target, for #V
    /// by 3 `positions` (+∞ when `positions` is shorter than the layout).
    /// Projected points count by their in-view distance (sketch units).
    pub fn max_error(&self, positions: &[[f64; 3]]) -> f64 {
        let positional = self
            .prescribed()
            .map(|(v, t)| match positions.get(v) {
                Some(p) => {
                    ((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + (p[2] - t[2]).powi(2)).sqrt()
                }
                None => f64::INFINITY,
            })
            .fold(0.0, f64::max);
        let projected = self.projection.as_ref().map_or(0.0, |pl| {
            pl.points
                .iter()
                .enumerate()
                .map(|(k, &(v, _))| positions.get(v).map_or(f64::INFINITY, |&p| pl.error(k, p)))
                .fold(0.0, f64::max)
        });
        positional.max(projected)
    }

    /// The soft term `Σ_s w_s ‖p_s − t_s‖²` (plus the projected points'
    /// `w ‖π(p) − t‖²`) of #V by 3 `positions`
    /// (docs/algorithms.md §1.4), which every method adds to its energy (+∞
    /// when `positions` is shorter than the layout).
    pub fn soft_energy(&self, positions: &[[f64; 3]]) -> f64 {
        let mut e = 0.0;
        for (s, &(v, w)) in self.key.soft.iter().enumerate() {
            let Some(p) = positions.get(v) else {
                return f64::INFINITY;
            };
            for (d, x) in p.iter().enumerate() {
                let r = x - self.soft_targets[(s, d)];
                e += w * r * r;
            }
        }
        if let Some(pl) = &self.projection {
            for (k, &(v, w)) in pl.points.iter().enumerate() {
                let Some(&p) = positions.get(v) else {
                    return f64::INFINITY;
                };
                e += w * pl.error(k, p).powi(2);
            }
        }
        e
    }
}

/// Layouts are equal when they resolve to the same roles, key and values
/// (whatever factorization they were last found to fit).
impl PartialEq for Layout {
    fn eq(&self, other: &Layout) -> bool {
        self.roles == other.roles
            && self.key == other.key
            && self.known_values == other.known_values
            && self.soft_targets == other.soft_targets
            && self.components_at_rest == other.components_at_rest
            && self.following_components == other.following_components
            && self.projection == other.projection
            && self.rotations == other.rotations
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::TriMesh;

    /// A unit square of two triangles (vertices 0-3) and a separate triangle (4-6).
    fn two_parts() -> (Vec<[f64; 3]>, Topology) {
        let positions = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [5.0, 0.0, 0.0],
            [6.0, 0.0, 0.0],
            [5.0, 1.0, 0.0],
        ];
        let mesh = TriMesh::new(positions.clone(), vec![[0, 1, 2], [0, 2, 3], [4, 5, 6]]).unwrap();
        let topology = Topology::build(&mesh);
        (positions, topology)
    }

    #[test]
    fn a_weight_is_a_finite_positive_number() {
        assert_eq!(Weight::new(2.5).map(Weight::get), Some(2.5));
        assert!(Weight::new(f64::MIN_POSITIVE).is_some());
        for w in [0.0, -0.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(Weight::new(w), None, "{w}");
        }
    }

    #[test]
    fn check_indices_names_the_first_bad_entry() {
        assert_eq!(check_indices(&[0, 3, 6], 7), Ok(()));
        assert_eq!(check_indices(&[], 0), Ok(()));
        assert_eq!(check_indices(&[1, 7, 9], 7), Err((1, 7)));
        assert_eq!(check_indices(&[0], 0), Err((0, 0)));
    }

    #[test]
    fn errors_name_the_entry_at_fault() {
        let (rest, topo) = two_parts();
        let resolve = |c: &Constraints| Layout::resolve(&rest, &topo, c).unwrap_err();
        let range = |part, index| ConstraintError::IndexOutOfRange {
            part,
            index,
            count: 7,
        };
        let c = Constraints {
            anchors: vec![0, 1, 9],
            ..Default::default()
        };
        assert_eq!(resolve(&c), range(ConstraintPart::Anchor(2), 9));
        let c = Constraints {
            roi: Some(vec![7, 0]),
            ..Default::default()
        };
        assert_eq!(resolve(&c), range(ConstraintPart::Roi(0), 7));
        let c = Constraints {
            handles: vec![(1, [0.0; 3]), (2, [0.0; 3]), (100, [0.0; 3])],
            ..Default::default()
        };
        assert_eq!(resolve(&c), range(ConstraintPart::Handle(2), 100));
        let c = Constraints {
            handles: vec![(1, [0.0; 3]), (2, [0.0, f64::INFINITY, 0.0])],
            ..Default::default()
        };
        assert_eq!(resolve(&c), ConstraintError::NonFiniteTarget { handle: 1 });
        let c = Constraints {
            handles: vec![(1, [0.0; 3]), (5, [0.0; 3])],
            roi: Some(vec![0, 1, 2, 3]),
            ..Default::default()
        };
        assert_eq!(
            resolve(&c),
            ConstraintError::HandleOutsideRoi {
                handle: 1,
                index: 5
            }
        );
        let msg = range(ConstraintPart::Roi(4), 8).to_string();
        assert!(msg.starts_with("roi entry 4: vertex index 8"), "{msg}");
    }

    #[test]
    fn resolution_assigns_roles_and_the_key_ignores_targets() {
        let (rest, topo) = two_parts();
        let c = Constraints {
            anchors: vec![0],
            handles: vec![(2, [1.0, 1.0, 3.0]), (2, [1.0, 1.0, 2.0])],
            ..Default::default()
        };
        let l = Layout::resolve(&rest, &topo, &c).unwrap();
        // Vertex 2 takes its last target; the triangle 4-6 is held by nothing.
        use Role::*;
        assert_eq!(l.roles(), &[Rest, Free, Hard, Free, Rest, Rest, Rest]);
        assert_eq!(l.known(), &[0, 2, 4, 5, 6]);
        // By default it follows: known in the system, not prescribed.
        assert_eq!(l.components_at_rest(), 0);
        assert_eq!(l.following_components(), &[1]);
        assert_eq!(l.following(), &[4, 5, 6]);
        assert_eq!(l.prescribed().map(|(v, _)| v).collect::<Vec<_>>(), [0, 2]);
        assert_eq!(l.vertex_count(), 7);
        assert_eq!(l.known_values()[(1, 2)], 2.0);
        assert_eq!(l.max_error(&rest), 2.0);
        let mut far = rest.clone();
        far[5] = [100.0, 0.0, 0.0];
        assert_eq!(l.max_error(&far), 2.0);
        assert_eq!(l.soft_energy(&rest), 0.0);

        // With `rest` it is prescribed at rest; the key is the same.
        let at_rest = Constraints {
            free_parts: FreeParts::Rest,
            ..c.clone()
        };
        let r = Layout::resolve(&rest, &topo, &at_rest).unwrap();
        assert_eq!(r.components_at_rest(), 1);
        assert!(r.following().is_empty() && r.following_components().is_empty());
        assert_eq!(r.key(), l.key());
        assert_ne!(r, l);
        assert_eq!(r.max_error(&far), 100.0 - 6.0);

        // Nothing held at all: nothing to follow, every part stays.
        let none = Layout::resolve(&rest, &topo, &Constraints::default()).unwrap();
        assert_eq!(none.components_at_rest(), 2);
        assert!(none.following().is_empty());

        // New targets, same constrained set: same key.
        let mut moved = c.clone();
        moved.handles = vec![(2, [0.0, 0.0, 0.0])];
        let m = Layout::resolve(&rest, &topo, &moved).unwrap();
        assert_eq!(m.key(), l.key());
        assert_ne!(m, l);

        // Soft handles: the weight is part of the key; the soft term is Σ w |p − t|².
        let soft = |w| {
            let mut s = c.clone();
            s.handle_weight = Weight::new(w);
            Layout::resolve(&rest, &topo, &s).unwrap()
        };
        let (s2, s3) = (soft(2.0), soft(3.0));
        assert_eq!(s2.soft(), &[(2, 2.0)]);
        assert_eq!(s2.known(), &[0, 4, 5, 6]);
        assert_ne!(s2.key(), s3.key());
        assert_eq!(s2.key(), soft(2.0).key());
        assert_eq!(s2.soft_energy(&rest), 2.0 * 4.0);
        assert_eq!(s2.soft_energy(&rest[..2]), f64::INFINITY);
        assert_eq!(s2.max_error(&rest[..2]), f64::INFINITY);
    }
}
