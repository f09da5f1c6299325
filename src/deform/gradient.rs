//! Deformation gradients in their vertex-only Poisson form (docs/algorithms.md
//! §5; Sumner & Popović, "Deformation Transfer for Triangle Meshes", SIGGRAPH
//! 2004; Botsch, Sumner, Pauly & Gross, "Deformation Transfer for
//! Detail-Preserving Surface Editing", VMV 2006; the sketch-fitting thesis
//! eq. 4.1–4.4).
//!
//! Energy (thesis eq. 4.4 divided by the shape weight α):
//!
//! `E(x) = Σ_f ψ_f ‖(Ṽ_f V_f⁻¹ − T_f)‖²_F + w Σ_{s ∈ soft} |x_s − c_s|²`,
//!
//! with `T_f` the target transformation of face f (identity by default,
//! [`Gradient::set_face_targets`]), ψ_f the face area, and hard handles and
//! vertices held at rest eliminated. With the fourth vertex of Sumner &
//! Popović a free unknown, minimising over it leaves, per coordinate d ∈ {x,
//! y, z} (§5.3):
//!
//! `(GᵀΨG) x_d = GᵀΨ t_d`,  Ψ = diag(ψ ⊗ 1₃),
//!
//! where `G` is the 3·#F by #V gradient operator
//! ([`gradient_operator`]) and `t_d` stacks row d of every `T_f`. With ψ =
//! area, `GᵀΨG = −L_cot` (§1.2). One #V by #V matrix serves the three
//! coordinates; it is factorized once per constrained set and a change of
//! targets `T_f` or of handle positions is a back-substitution.
//!
//! Weights: only β/α of thesis eq. 4.4 matters. The soft handle weight `w`
//! of [`Constraints::handle_weight`](crate::deform::Constraints) *is* β/α:
//! the thesis' experiments (α = 0.2, β = 1.0) correspond to `w = 5`. The
//! energy above is twice the objective
//! [`FixedQuadratic`](crate::deform::solver::FixedQuadratic) minimises, so `w`
//! enters its diagonal unchanged.
//!
//! Per-coordinate constraints ([`AxisConstraints`], [`Gradient::solve_axes`])
//! serve projection constraints (§8.3: in the view frame a sketch point pins
//! the two image coordinates and leaves depth free). A coordinate that no
//! constraint pins on some connected piece is singular (translation null
//! space, §5.5). That is detected before factorizing and reported as
//! [`SolverError::NotPositiveDefinite`], or, with the depth gauge
//! ([`Gradient::set_gauge`]) on, regularised by `ε ‖x_d − x_current,d‖²` on
//! that piece (ε relative to the mean diagonal of `GᵀΨG`), which keeps its
//! centroid where it was.
//!
//! Policy for vertices without energy (in no face with a non-zero gradient,
//! e.g. only in degenerate faces): as in [`laplacian`](crate::deform::laplacian),
//! they are eliminated, staying at rest when free, at their target when soft.

use faer::sparse::linalg::matmul::sparse_sparse_matmul;
use faer::{Mat, Par};
use nalgebra::{Matrix3, Vector3};
use thiserror::Error;

use crate::deform::constraints::{ConstraintError, LayoutKey};
use crate::deform::operators::{face_areas, gradient_operator};
use crate::deform::prepared::KeyedSystem;
use crate::deform::solver::{SolverError, SparseMatrix};
use crate::deform::{DeformError, Layout, PreparedMethod, Solution};
use crate::mesh::{Topology, TriMesh};

/// Default relative strength of the depth gauge: ε = `DEFAULT_GAUGE` × the
/// mean diagonal of `GᵀΨG` (docs/algorithms.md §5.5).
pub const DEFAULT_GAUGE: f64 = 1e-8;

/// Why face targets or face weights were refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum GradientError {
    #[error("{given} face values for a mesh with {faces} faces")]
    FaceCount { given: usize, faces: usize },
    #[error("the target of face {face} is not finite")]
    NonFiniteTarget { face: usize },
    #[error("the weight of face {face} must be a finite number > 0")]
    BadFaceWeight { face: usize },
}

/// Positional constraints on one coordinate of the solve.
///
/// A vertex listed twice in one list takes its last entry; a vertex both
/// fixed and soft is fixed.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AxisConstraints {
    /// (vertex, value): the coordinate is prescribed exactly (eliminated).
    pub fixed: Vec<(u32, f64)>,
    /// (vertex, target, weight w > 0): the soft term `w (x_v − target)²`,
    /// `w` = β/α of thesis eq. 4.4.
    pub soft: Vec<(u32, f64, f64)>,
}

/// Marker of a vertex in no piece (no energy).
const NO_PIECE: u32 = u32::MAX;

/// Connected pieces of the gradient energy: vertices joined by faces whose
/// gradient rows are non-zero. `GᵀΨG` restricted to one piece has exactly
/// the constants as null space (docs/algorithms.md §5.5), so a piece needs
/// one pinned vertex per coordinate.
#[derive(Debug, Clone)]
pub(crate) struct Pieces {
    /// #V: piece of each vertex, [`NO_PIECE`] for vertices without energy.
    of: Vec<u32>,
    count: usize,
}

impl Pieces {
    /// Pieces of the faces of `mesh` with a non-zero row in `g`
    /// (3·#F by #V, [`gradient_operator`] layout).
    pub(crate) fn new(mesh: &TriMesh, g: &SparseMatrix) -> Pieces {
        let n = mesh.positions.len();
        let m = mesh.triangles.len();
        let mut active = vec![false; m];
        for c in 0..g.ncols() {
            for (&r, &v) in g.row_idx_of_col_raw(c).iter().zip(g.val_of_col(c)) {
                if v != 0.0 {
                    active[r % m] = true;
                }
            }
        }
        // Union-find over the corners of the active faces.
        let mut parent: Vec<usize> = (0..n).collect();
        fn root(parent: &mut [usize], mut v: usize) -> usize {
            while parent[v] != v {
                parent[v] = parent[parent[v]];
                v = parent[v];
            }
            v
        }
        let mut touched = vec![false; n];
        for (t, _) in mesh.triangles.iter().zip(&active).filter(|(_, &a)| a) {
            let t = t.map(|v| v as usize);
            if t.iter().any(|&v| v >= n) {
                continue;
            }
            for &v in &t {
                touched[v] = true;
            }
            let r0 = root(&mut parent, t[0]);
            for &v in &t[1..] {
                let r = root(&mut parent, v);
                parent[r] = r0;
            }
        }
        let mut label = vec![NO_PIECE; n];
        let mut of = vec![NO_PIECE; n];
        let mut count = 0;
        for v in 0..n {
            if touched[v] {
                let r = root(&mut parent, v);
                if label[r] == NO_PIECE {
                    label[r] = count as u32;
                    count += 1;
                }
                of[v] = label[r];
            }
        }
        Pieces { of, count }
    }

    /// The piece of `v`, `None` for a vertex without energy.
    pub(crate) fn of(&self, v: usize) -> Option<usize> {
        (self.of[v] != NO_PIECE).then_some(self.of[v] as usize)
    }

    pub(crate) fn count(&self) -> usize {
        self.count
    }
}

/// `GᵀΨG` for a 3·#F by #V `g` and #F face weights `psi` (#V by #V,
/// symmetric PSD; docs/algorithms.md §5.3).
pub fn poisson_matrix(g: &SparseMatrix, psi: &[f64]) -> SparseMatrix {
    let m = psi.len();
    let mut wg = g.clone();
    for c in 0..g.ncols() {
        for (v, &r) in wg.val_of_col_mut(c).iter_mut().zip(g.row_idx_of_col_raw(c)) {
            *v *= psi[r % m];
        }
    }
    let gt = g
        .as_ref()
        .transpose()
        .to_col_major()
        .expect("transposing allocates only");
    sparse_sparse_matmul(gt.as_ref(), wg.as_ref(), 1.0, Par::Seq)
        .expect("the product of two in-range sparse matrices allocates only")
}

/// One coordinate's constraints resolved into the solver's unknowns.
struct ResolvedAxis {
    /// Sorted eliminated vertices and their values.
    known: Vec<usize>,
    known_values: Vec<f64>,
    /// (vertex, weight) soft entries (handles and gauge) and their targets.
    soft: Vec<(usize, f64)>,
    soft_targets: Vec<f64>,
    /// Per entry of `soft`: a handle (`true`) or the gauge, for the energy.
    handle_soft: Vec<bool>,
}

impl ResolvedAxis {
    fn key(&self) -> LayoutKey {
        LayoutKey {
            known: self.known.clone(),
            soft: self.soft.iter().map(|&(v, w)| (v, w.to_bits())).collect(),
        }
    }

    /// Whether both axes give the same system matrix.
    fn same_system(&self, other: &ResolvedAxis) -> bool {
        self.known == other.known
            && self.soft.len() == other.soft.len()
            && self
                .soft
                .iter()
                .zip(&other.soft)
                .all(|(a, b)| a.0 == b.0 && a.1.to_bits() == b.1.to_bits())
    }
}

/// A factorized system and the key it was prepared for.
struct Slot {
    key: LayoutKey,
    system: KeyedSystem,
}

/// The deformation-gradient method: `GᵀΨG`, the targets' right-hand side
/// and up to three factorized systems (one per distinct coordinate layout).
pub struct Gradient {
    rest: Vec<[f64; 3]>,
    /// 3·#F by #V gradient operator.
    g: SparseMatrix,
    /// #F face weights ψ.
    psi: Vec<f64>,
    /// #F unit rest normals (zero for faces without gradient).
    normals: Vec<Vector3<f64>>,
    /// #V by #V `GᵀΨG`.
    k: SparseMatrix,
    /// #F targets `T_f`.
    targets: Vec<Matrix3<f64>>,
    /// #V by 3 `GᵀΨ t_d`.
    b: Mat<f64>,
    pieces: Pieces,
    /// Relative gauge strength, `None` when off.
    gauge: Option<f64>,
    mean_diagonal: f64,
    slots: Vec<Slot>,
    factor_limit: Option<usize>,
    factorizations: usize,
}

impl std::fmt::Debug for Gradient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gradient")
            .field("n", &self.rest.len())
            .field("faces", &self.psi.len())
            .field("gauge", &self.gauge)
            .field("systems", &self.slots.len())
            .finish()
    }
}

impl Gradient {
    /// The method on a rest mesh with ψ = face area and identity targets.
    pub fn new(mesh: &TriMesh, _topology: &Topology) -> Self {
        Self::build(mesh, face_areas(mesh))
    }

    /// The method with caller-chosen face weights ψ (#F, each finite > 0;
    /// Popa et al.'s "stiffness", thesis eq. 4.1) and identity targets.
    pub fn with_face_weights(
        mesh: &TriMesh,
        _topology: &Topology,
        psi: &[f64],
    ) -> Result<Self, GradientError> {
        let faces = mesh.triangles.len();
        if psi.len() != faces {
            return Err(GradientError::FaceCount {
                given: psi.len(),
                faces,
            });
        }
        if let Some(face) = psi.iter().position(|w| !(w.is_finite() && *w > 0.0)) {
            return Err(GradientError::BadFaceWeight { face });
        }
        Ok(Self::build(mesh, psi.to_vec()))
    }

    fn build(mesh: &TriMesh, psi: Vec<f64>) -> Self {
        let n = mesh.positions.len();
        let m = mesh.triangles.len();
        let g = gradient_operator(mesh);
        let k = poisson_matrix(&g, &psi);
        let pieces = Pieces::new(mesh, &g);
        let normals = mesh
            .triangles
            .iter()
            .map(|t| {
                let p = |i: usize| {
                    mesh.positions
                        .get(t[i] as usize)
                        .map_or(Vector3::zeros(), |q| Vector3::from(*q))
                };
                let c = (p(1) - p(0)).cross(&(p(2) - p(0)));
                c.try_normalize(0.0).unwrap_or_else(Vector3::zeros)
            })
            .collect();
        let (mut sum, mut count) = (0.0, 0usize);
        for c in 0..n {
            if pieces.of(c).is_some() {
                for (&r, &v) in k.row_idx_of_col_raw(c).iter().zip(k.val_of_col(c)) {
                    if r == c {
                        sum += v;
                    }
                }
                count += 1;
            }
        }
        let mut this = Gradient {
            rest: mesh.positions.clone(),
            g,
            psi,
            normals,
            k,
            targets: vec![Matrix3::identity(); m],
            b: Mat::zeros(n, 3),
            pieces,
            gauge: None,
            mean_diagonal: if count > 0 { sum / count as f64 } else { 0.0 },
            slots: Vec::new(),
            factor_limit: None,
            factorizations: 0,
        };
        this.update_rhs();
        this
    }

    /// Replace the per-face targets `T_f` (#F; identity at construction).
    /// Changes only the right-hand side: the factorization is kept.
    pub fn set_face_targets(&mut self, targets: &[Matrix3<f64>]) -> Result<(), GradientError> {
        let faces = self.psi.len();
        if targets.len() != faces {
            return Err(GradientError::FaceCount {
                given: targets.len(),
                faces,
            });
        }
        if let Some(face) = targets
            .iter()
            .position(|t| t.iter().any(|x| !x.is_finite()))
        {
            return Err(GradientError::NonFiniteTarget { face });
        }
        self.targets.copy_from_slice(targets);
        self.update_rhs();
        Ok(())
    }

    /// The current #F targets.
    pub fn face_targets(&self) -> &[Matrix3<f64>] {
        &self.targets
    }

    /// The #F face weights ψ.
    pub fn face_weights(&self) -> &[f64] {
        &self.psi
    }

    /// Turn the depth gauge on (`Some(relative)`, e.g. [`DEFAULT_GAUGE`]) or
    /// off (`None`, the default). On, a coordinate left unpinned on a piece
    /// gets `ε ‖x_d − x_current,d‖²` there, `ε = relative × mean diag(GᵀΨG)`;
    /// off, such a layout is refused as singular. A non-finite or
    /// non-positive `relative` turns it off.
    pub fn set_gauge(&mut self, relative: Option<f64>) {
        self.gauge = relative.filter(|r| r.is_finite() && *r > 0.0);
    }

    /// The #V by #V system matrix `GᵀΨG` before elimination.
    pub fn system_matrix(&self) -> &SparseMatrix {
        &self.k
    }

    /// The 3·#F by #V gradient operator.
    pub fn gradient(&self) -> &SparseMatrix {
        &self.g
    }

    /// Distinct factorized systems (1 when all coordinates share constraints).
    pub fn systems(&self) -> usize {
        self.slots.len()
    }

    /// Numeric factorizations so far, over all systems.
    pub fn factorizations(&self) -> usize {
        self.factorizations
    }

    /// `b_d = GᵀΨ t_d`: `(b_d)_v = Σ_{f ∋ v} ψ_f ∇φ_v^f · T_f[d, :]` (the
    /// divergence of the target field, docs/algorithms.md §5.3).
    fn update_rhs(&mut self) {
        let m = self.psi.len();
        self.b.fill(0.0);
        for v in 0..self.g.ncols() {
            for (&r, &gv) in self
                .g
                .row_idx_of_col_raw(v)
                .iter()
                .zip(self.g.val_of_col(v))
            {
                let (f, c) = (r % m, r / m);
                let w = gv * self.psi[f];
                for d in 0..3 {
                    self.b[(v, d)] += w * self.targets[f][(d, c)];
                }
            }
        }
    }

    /// Check one coordinate's constraints: indices in range, finite values,
    /// finite weights > 0.
    fn validate_axis(&self, axis: &AxisConstraints) -> Result<(), ConstraintError> {
        let n = self.rest.len();
        let check = |i: u32| {
            if (i as usize) < n {
                Ok(())
            } else {
                Err(ConstraintError::IndexOutOfRange { index: i, count: n })
            }
        };
        for (h, &(v, t, w)) in axis.soft.iter().enumerate() {
            check(v)?;
            if !t.is_finite() {
                return Err(ConstraintError::NonFiniteTarget { index: h });
            }
            if !(w.is_finite() && w > 0.0) {
                return Err(ConstraintError::BadWeight);
            }
        }
        for (h, &(v, t)) in axis.fixed.iter().enumerate() {
            check(v)?;
            if !t.is_finite() {
                return Err(ConstraintError::NonFiniteTarget { index: h });
            }
        }
        Ok(())
    }

    /// Resolve coordinate `d`'s (validated) constraints; `current` (#V by 3)
    /// gives the gauge targets (rest when `None`).
    fn resolve_axis(
        &self,
        d: usize,
        axis: &AxisConstraints,
        current: Option<&[[f64; 3]]>,
    ) -> Result<ResolvedAxis, DeformError> {
        let n = self.rest.len();
        #[derive(Clone, Copy)]
        enum State {
            Free,
            Fixed(f64),
            Soft(f64, f64),
        }
        let mut state = vec![State::Free; n];
        for &(v, t, w) in &axis.soft {
            state[v as usize] = State::Soft(t, w);
        }
        for &(v, t) in &axis.fixed {
            state[v as usize] = State::Fixed(t);
        }
        let mut pinned = vec![false; self.pieces.count()];
        for (v, s) in state.iter().enumerate() {
            if let (Some(p), State::Fixed(_) | State::Soft(..)) = (self.pieces.of(v), s) {
                pinned[p] = true;
            }
        }
        let eps = self.gauge.map(|r| r * self.mean_diagonal);
        let mut r = ResolvedAxis {
            known: Vec::new(),
            known_values: Vec::new(),
            soft: Vec::new(),
            soft_targets: Vec::new(),
            handle_soft: Vec::new(),
        };
        for (v, &s) in state.iter().enumerate() {
            match (self.pieces.of(v), s) {
                (_, State::Fixed(t)) | (None, State::Soft(t, _)) => {
                    r.known.push(v);
                    r.known_values.push(t);
                }
                (None, State::Free) => {
                    r.known.push(v);
                    r.known_values.push(self.rest[v][d]);
                }
                (Some(_), State::Soft(t, w)) => {
                    r.soft.push((v, w));
                    r.soft_targets.push(t);
                    r.handle_soft.push(true);
                }
                (Some(p), State::Free) if !pinned[p] => {
                    let Some(eps) = eps else {
                        return Err(SolverError::NotPositiveDefinite.into());
                    };
                    r.soft.push((v, eps));
                    r.soft_targets
                        .push(current.map_or(self.rest[v][d], |c| c[v][d]));
                    r.handle_soft.push(false);
                }
                (Some(_), State::Free) => {}
            }
        }
        Ok(r)
    }

    fn resolve_axes(
        &self,
        axes: &[AxisConstraints; 3],
        current: Option<&[[f64; 3]]>,
    ) -> Result<[ResolvedAxis; 3], DeformError> {
        if let Some(c) = current {
            if c.len() != self.rest.len() || c.iter().flatten().any(|x| !x.is_finite()) {
                return Err(SolverError::Construction(format!(
                    "the current positions must be {} finite points",
                    self.rest.len()
                ))
                .into());
            }
        }
        for axis in axes {
            self.validate_axis(axis)?;
        }
        Ok([
            self.resolve_axis(0, &axes[0], current)?,
            self.resolve_axis(1, &axes[1], current)?,
            self.resolve_axis(2, &axes[2], current)?,
        ])
    }

    /// For each coordinate, the index of its group of coordinates sharing
    /// one system, and each group's first coordinate.
    fn groups(axes: &[ResolvedAxis; 3]) -> ([usize; 3], Vec<usize>) {
        let mut first: Vec<usize> = Vec::with_capacity(3);
        let mut group = [0; 3];
        for d in 0..3 {
            group[d] = match first.iter().position(|&r| axes[r].same_system(&axes[d])) {
                Some(g) => g,
                None => {
                    first.push(d);
                    first.len() - 1
                }
            };
        }
        (group, first)
    }

    /// Make `self.slots[g]` the system of group g. Returns whether anything
    /// was (re)factorized. On error nothing stays prepared.
    fn prepare_resolved(&mut self, axes: &[ResolvedAxis; 3]) -> Result<bool, DeformError> {
        let (_, first) = Self::groups(axes);
        let mut old = std::mem::take(&mut self.slots);
        let mut slots = Vec::with_capacity(first.len());
        let mut refactorized = false;
        for &d in &first {
            let key = axes[d].key();
            if let Some(i) = old.iter().position(|s| s.key == key) {
                slots.push(old.swap_remove(i));
                continue;
            }
            // A slot with the same eliminated set keeps its symbolic analysis.
            let reuse = old
                .iter()
                .position(|s| s.key.known == key.known)
                .or((!old.is_empty()).then_some(0));
            let mut slot = match reuse {
                Some(i) => old.swap_remove(i),
                None => {
                    let mut system = KeyedSystem::default();
                    if let Some(limit) = self.factor_limit {
                        system.set_factor_limit(limit);
                    }
                    Slot {
                        key: key.clone(),
                        system,
                    }
                }
            };
            slot.system
                .rebuild(key.clone(), &self.k, &axes[d].known, &axes[d].soft)?;
            slot.key = key;
            self.factorizations += 1;
            refactorized = true;
            slots.push(slot);
        }
        self.slots = slots;
        Ok(refactorized)
    }

    /// Prepare the systems for per-coordinate constraints (x, y, z).
    /// Returns whether this (re)factorized.
    pub fn prepare_axes(&mut self, axes: &[AxisConstraints; 3]) -> Result<bool, DeformError> {
        let resolved = self.resolve_axes(axes, None)?;
        self.prepare_resolved(&resolved)
    }

    /// Solve with per-coordinate constraints (x, y, z), factorizing only
    /// when a coordinate's constrained set, weights or gauge set changed.
    /// `current` (#V by 3) is where the gauge holds unpinned pieces.
    pub fn solve_axes(
        &mut self,
        axes: &[AxisConstraints; 3],
        current: &[[f64; 3]],
    ) -> Result<Solution, DeformError> {
        let resolved = self.resolve_axes(axes, Some(current))?;
        self.prepare_resolved(&resolved)?;
        let (group, first) = Self::groups(&resolved);
        let n = self.rest.len();
        let mut x = Mat::<f64>::zeros(n, 3);
        for (g, &rep) in first.iter().enumerate() {
            let cols: Vec<usize> = (0..3).filter(|&d| group[d] == g).collect();
            let c = cols.len();
            let b = Mat::from_fn(n, c, |i, j| self.b[(i, cols[j])]);
            let kv = Mat::from_fn(resolved[rep].known.len(), c, |i, j| {
                resolved[cols[j]].known_values[i]
            });
            let st = Mat::from_fn(resolved[rep].soft.len(), c, |i, j| {
                resolved[cols[j]].soft_targets[i]
            });
            let mut out = Mat::zeros(n, c);
            self.slots[g].system.system_mut()?.solve_into(
                b.as_ref(),
                kv.as_ref(),
                st.as_ref(),
                out.as_mut(),
            )?;
            for (j, &d) in cols.iter().enumerate() {
                for i in 0..n {
                    x[(i, d)] = out[(i, j)];
                }
            }
        }
        let mut energy = self.shape_energy(&x);
        for (d, r) in resolved.iter().enumerate() {
            for (s, &(v, w)) in r.soft.iter().enumerate() {
                if r.handle_soft[s] {
                    energy += w * (x[(v, d)] - r.soft_targets[s]).powi(2);
                }
            }
        }
        let positions: Vec<[f64; 3]> = (0..n).map(|i| [x[(i, 0)], x[(i, 1)], x[(i, 2)]]).collect();
        if positions.iter().flatten().any(|c| !c.is_finite()) {
            return Err(SolverError::NonFinite.into());
        }
        Ok(Solution {
            positions,
            energy: energy.is_finite().then_some(energy),
            iterations: 1,
        })
    }

    /// `Σ_f ψ_f ‖(∇x − T_f) P_f‖²_F` with `P_f` the projection on face f's
    /// plane: the Sumner–Popović term with its fourth vertex at the optimum
    /// (the normal part of `T_f` is free, docs/algorithms.md §5.3), zero at
    /// rest for `T = I` and for a rigid motion with `T = R`.
    fn shape_energy(&self, x: &Mat<f64>) -> f64 {
        let m = self.psi.len();
        let mut gx = Mat::<f64>::zeros(3 * m, 3);
        for v in 0..self.g.ncols() {
            for (&r, &gv) in self
                .g
                .row_idx_of_col_raw(v)
                .iter()
                .zip(self.g.val_of_col(v))
            {
                for d in 0..3 {
                    gx[(r, d)] += gv * x[(v, d)];
                }
            }
        }
        let mut e = 0.0;
        for f in 0..m {
            let nf = self.normals[f];
            if nf == Vector3::zeros() {
                continue;
            }
            for d in 0..3 {
                let grad = Vector3::new(gx[(f, d)], gx[(m + f, d)], gx[(2 * m + f, d)]);
                let r = grad - self.targets[f].row(d).transpose();
                e += self.psi[f] * (r - r.dot(&nf) * nf).norm_squared();
            }
        }
        e
    }
}

/// The same constraints on x, y and z, from a resolved layout.
fn axes_of(layout: &Layout) -> [AxisConstraints; 3] {
    std::array::from_fn(|d| AxisConstraints {
        fixed: layout
            .known
            .iter()
            .enumerate()
            .map(|(i, &v)| (v as u32, layout.known_values[(i, d)]))
            .collect(),
        soft: layout
            .soft
            .iter()
            .enumerate()
            .map(|(i, &(v, w))| (v as u32, layout.soft_targets[(i, d)], w))
            .collect(),
    })
}

impl PreparedMethod for Gradient {
    fn prepare(&mut self, layout: &Layout) -> Result<bool, DeformError> {
        self.prepare_axes(&axes_of(layout))
    }

    fn solve(&mut self, layout: &Layout, initial: &[[f64; 3]]) -> Result<Solution, DeformError> {
        self.solve_axes(&axes_of(layout), initial)
    }

    fn factor_bytes(&self) -> usize {
        self.slots.iter().map(|s| s.system.bytes()).sum()
    }

    fn set_factor_limit(&mut self, bytes: usize) {
        self.factor_limit = Some(bytes);
        for s in &mut self.slots {
            s.system.set_factor_limit(bytes);
        }
    }

    fn factor_len(&self) -> usize {
        self.slots.iter().map(|s| s.system.factor_len()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two triangles joined only through a degenerate (collinear) face, plus
    /// an isolated vertex in no face.
    fn bridged() -> TriMesh {
        TriMesh::new(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [3.0, 0.0, 0.0],
                [4.0, 0.0, 0.0],
                [3.0, 1.0, 0.0],
                [2.0, 0.0, 0.0],
                [9.0, 9.0, 9.0],
            ],
            vec![[0, 1, 2], [3, 4, 5], [1, 6, 3]],
        )
        .unwrap()
    }

    #[test]
    fn pieces_follow_faces_with_energy() {
        let mesh = bridged();
        let p = Pieces::new(&mesh, &gradient_operator(&mesh));
        assert_eq!(p.count(), 2);
        assert!(p.of(0) == p.of(1) && p.of(1) == p.of(2) && p.of(0).is_some());
        assert!(p.of(3) == p.of(4) && p.of(4) == p.of(5) && p.of(3) != p.of(0));
        // Vertex 6 is only in the degenerate face, 7 in none.
        assert_eq!((p.of(6), p.of(7)), (None, None));
    }

    #[test]
    fn rhs_of_identity_targets_is_the_rest_divergence() {
        // K x_rest = GᵀΨ t for T = I: the rest mesh is the unconstrained optimum.
        let mesh = bridged();
        let g = Gradient::new(&mesh, &Topology::build(&mesh));
        let n = mesh.positions.len();
        for d in 0..3 {
            for i in 0..n {
                let mut kx = 0.0;
                for c in 0..n {
                    for (&r, &v) in g.k.row_idx_of_col_raw(c).iter().zip(g.k.val_of_col(c)) {
                        if r == i {
                            kx += v * mesh.positions[c][d];
                        }
                    }
                }
                assert!((kx - g.b[(i, d)]).abs() < 1e-12, "({i},{d})");
            }
        }
    }

    #[test]
    fn a_piece_cut_off_by_a_degenerate_face_is_not_pinned_by_its_neighbour() {
        let mesh = bridged();
        let mut g = Gradient::new(&mesh, &Topology::build(&mesh));
        // Pin only the first triangle: the second piece is free in every coordinate.
        let axes: [AxisConstraints; 3] = std::array::from_fn(|d| AxisConstraints {
            fixed: vec![(0, mesh.positions[0][d]), (1, mesh.positions[1][d] + 0.5)],
            soft: Vec::new(),
        });
        let e = g.solve_axes(&axes, &mesh.positions).unwrap_err();
        assert_eq!(e, DeformError::Solver(SolverError::NotPositiveDefinite));
        g.set_gauge(Some(DEFAULT_GAUGE));
        let x = g.solve_axes(&axes, &mesh.positions).unwrap().positions;
        // The free piece keeps its shape and place (T = I, gauge to current);
        // the energy-less vertices stay at rest.
        for (v, (p, q)) in x.iter().zip(&mesh.positions).enumerate().skip(3) {
            assert!(p.iter().zip(q).all(|(a, b)| (a - b).abs() < 1e-6), "{v}");
        }
        assert_eq!(x[1][0], 1.5);
    }

    #[test]
    fn bad_face_weights_and_constraints_are_refused() {
        let mesh = bridged();
        let topo = Topology::build(&mesh);
        assert_eq!(
            Gradient::with_face_weights(&mesh, &topo, &[1.0, 0.0, 1.0]).unwrap_err(),
            GradientError::BadFaceWeight { face: 1 }
        );
        assert!(Gradient::with_face_weights(&mesh, &topo, &[1.0]).is_err());
        let mut g = Gradient::new(&mesh, &topo);
        let mut axes: [AxisConstraints; 3] = Default::default();
        axes[1].fixed.push((99, 0.0));
        assert!(matches!(
            g.solve_axes(&axes, &mesh.positions),
            Err(DeformError::Constraint(ConstraintError::IndexOutOfRange {
                index: 99,
                ..
            }))
        ));
        axes[1].fixed.clear();
        axes[1].soft.push((0, 1.0, -2.0));
        assert_eq!(
            g.solve_axes(&axes, &mesh.positions).unwrap_err(),
            DeformError::Constraint(ConstraintError::BadWeight)
        );
        axes[1].soft.clear();
        axes[2].fixed.push((0, f64::INFINITY));
        assert!(g.solve_axes(&axes, &mesh.positions).is_err());
        assert!(g
            .solve_axes(&Default::default(), &mesh.positions[1..])
            .is_err());
    }
}
