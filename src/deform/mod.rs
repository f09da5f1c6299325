//! The deformation engine: operators, the factorize-once solver, constraints
//! and one file per method. Plain Rust: no tokio, no HTTP.
//!
//! The object API follows CGAL's `Surface_mesh_deformation` in three stages:
//!
//! 1. **precompute** — [`Deformer::new`] builds the method's operators on the
//!    rest mesh (Laplacians, `LᵀL`, LSE's similarity fits, ARAP's clamped
//!    cotangent matrix); nothing depends on constraints yet;
//! 2. **preprocess** — [`Deformer::layout`] resolves [`Constraints`] (ROI,
//!    anchors, handles) into a [`Layout`], checking them and computing once
//!    the [`LayoutKey`] (known set and soft weights) that decides the system
//!    matrix; [`Deformer::preprocess`] factorizes only when that key differs
//!    from the prepared one. [`Deformer::needs_factorization`] tells in
//!    advance, so a caller can take a memory budget only then;
//! 3. **deform** — [`Deformer::deform_prepared`]`(layout, iterations,
//!    tolerance)` solves for the layout's targets, starting iterative methods
//!    from the current positions: CGAL's `deform(iterations, tolerance)`.
//!    Iterations and tolerance are arguments of the solve; [`Params`] holds
//!    the defaults [`Deformer::deform`] uses.
//!
//! [`Deformer::deform`] runs all three for a set of constraints. A method is a
//! [`PreparedMethod`]: its operators plus a [`KeyedSystem`] that holds the
//! factorization, the key it was made for and the memory limit.
//!
//! Methods (docs/algorithms.md §2-5):
//! - [`laplacian`]: naive Laplacian editing, uniform or cotangent weights;
//! - [`lse`]: Laplacian surface editing with linearised similarity transforms
//!   (Sorkine et al. 2004), a coupled 3n×3n system;
//! - [`arap`]: as-rigid-as-possible local/global iterations (Sorkine & Alexa
//!   2007), with the rotation fitting of its local step in [`rotations`];
//! - [`gradient`]: deformation gradients in Poisson form with per-face target
//!   transformations (Sumner & Popović 2004; Botsch et al. 2006), whose
//!   rotations [`rotation_field`] propagates from anchors (Popa et al. 2006;
//!   docs/algorithms.md §5).

pub mod anchor_rotation;
pub mod arap;
pub mod constraints;
mod elimination;
pub mod follow;
pub mod footprint;
pub mod gradient;
pub mod laplacian;
pub mod lse;
pub mod operators;
pub mod prepared;
pub mod rotation_field;
pub mod solver;

use std::sync::Arc;
use std::time::Instant;

use thiserror::Error;

pub use constraints::{
    check_indices, ConstraintError, ConstraintPart, Constraints, FreeParts, Layout, LayoutKey,
    ProjectedLayout, Projection, Role, RotationGroup, Weight,
};
pub use follow::Followers;
pub use prepared::KeyedSystem;
pub use solver::SolverError;

use crate::mesh::{Connectivity, Topology, TriMesh};

/// Deformation method. Its [`name`](Method::name) is how requests and stored
/// session records spell it (serde uses the same names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(into = "&'static str", try_from = "String")]
pub enum Method {
    Laplacian,
    Lse,
    Arap,
    Gradient,
}

/// Edge weights of the Laplacian, named like [`Method`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(into = "&'static str", try_from = "String")]
pub enum Weights {
    Cotangent,
    Uniform,
}

crate::names::named!(Method {
    Arap => "arap",
    Laplacian => "laplacian",
    Lse => "lse",
    Gradient => "gradient",
});

crate::names::named!(Weights {
    Cotangent => "cotangent",
    Uniform => "uniform",
});

/// Method parameters: the method and weights the operators are built with,
/// and the default iterations and tolerance of [`Deformer::deform`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    pub method: Method,
    pub weights: Weights,
    /// ARAP: maximum local/global iterations.
    pub iterations: usize,
    /// ARAP: stop when the relative energy change falls below this.
    pub tolerance: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            method: Method::Arap,
            weights: Weights::Cotangent,
            iterations: 10,
            tolerance: 1e-4,
        }
    }
}

/// Why a deformation failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DeformError {
    #[error(transparent)]
    Constraint(#[from] ConstraintError),
    #[error(transparent)]
    Solver(#[from] SolverError),
}

/// The answer of one solve.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// #V by 3 deformed positions.
    pub positions: Vec<[f64; 3]>,
    /// The method's energy at the solution (ARAP: the ARAP energy; linear
    /// methods: their quadratic energy), soft term included, when finite.
    pub energy: Option<f64>,
    /// Iterations run (1 for the linear methods).
    pub iterations: usize,
}

impl Solution {
    /// A solution whose energy is reported when finite.
    pub fn new(positions: Vec<[f64; 3]>, energy: f64, iterations: usize) -> Solution {
        Solution {
            positions,
            energy: energy.is_finite().then_some(energy),
            iterations,
        }
    }

    /// A linear method's answer: one iteration, energy `distortion` plus the
    /// layout's soft term ([`Layout::soft_energy`]).
    pub fn linear(layout: &Layout, positions: Vec<[f64; 3]>, distortion: f64) -> Solution {
        let energy = distortion + layout.soft_energy(&positions);
        Solution::new(positions, energy, 1)
    }
}

/// A method with its precomputed operators and, once prepared, its factorized
/// system (a [`KeyedSystem`]).
///
/// [`prepare`](Self::prepare) must be called with a layout before
/// [`solve`](Self::solve) is called with a layout of the same
/// [`Layout::key`]; `solve` never factorizes.
pub trait PreparedMethod: Send {
    /// Number of vertices (#V) of the rest mesh.
    fn vertex_count(&self) -> usize;

    /// The factorized system and its bookkeeping.
    fn system(&self) -> &KeyedSystem;

    fn system_mut(&mut self) -> &mut KeyedSystem;

    /// Build and factorize the system for `layout` (through
    /// [`KeyedSystem::rebuild`]). Called by [`prepare`](Self::prepare) when
    /// the system does not fit the layout.
    fn factorize(&mut self, layout: &Layout) -> Result<(), DeformError>;

    /// Solve the prepared system for the layout's targets. `initial` (#V by
    /// 3) is the starting point of iterative methods (the previous solution
    /// or the rest mesh); they run at most `iterations` (at least 1) and stop
    /// when the relative energy change falls below `tolerance`. Linear
    /// methods ignore all three. [`SolverError::NotPrepared`] unless the
    /// system was prepared for this layout's key.
    fn solve(
        &mut self,
        layout: &Layout,
        initial: &[[f64; 3]],
        iterations: usize,
        tolerance: f64,
    ) -> Result<Solution, DeformError>;

    /// Make the system match `layout`. Returns `true` when it (re)factorized,
    /// `false` when the current factorization already fits (same key).
    fn prepare(&mut self, layout: &Layout) -> Result<bool, DeformError> {
        if self.system().fits(layout) {
            return Ok(false);
        }
        if layout.vertex_count() != self.vertex_count() {
            return Err(SolverError::Shape(format!(
                "the layout has {} vertices, the mesh {}",
                layout.vertex_count(),
                self.vertex_count()
            ))
            .into());
        }
        self.factorize(layout)?;
        Ok(true)
    }

    /// Heap bytes of everything else the method holds: its operators on the
    /// rest mesh, positions and work buffers, and any auxiliary
    /// factorization (the gradient method's rotation field).
    fn state_bytes(&self) -> usize;

    /// Bytes held by the factorization and the prepared system.
    fn factor_bytes(&self) -> usize {
        self.system().bytes()
    }

    /// Refuse later factorizations whose factor values exceed `bytes`
    /// ([`SolverError::TooLarge`], detected before allocating them).
    fn set_factor_limit(&mut self, bytes: usize) {
        self.system_mut().set_factor_limit(bytes);
    }

    /// Stored values of the factor (nnz(L) for a simplicial factor), 0 before `prepare`.
    fn factor_len(&self) -> usize {
        self.system().factor_len()
    }
}

/// Build the method object for `params` on a rest mesh (operators only; the
/// iterations and tolerance of `params` are solve arguments).
pub fn build_method(
    mesh: &TriMesh,
    topology: &Topology,
    params: &Params,
) -> Box<dyn PreparedMethod> {
    match params.method {
        Method::Laplacian => Box::new(laplacian::Laplacian::new(mesh, topology, params.weights)),
        Method::Lse => Box::new(lse::Lse::new(mesh, topology, params.weights)),
        Method::Arap => Box::new(arap::Arap::with_weights(mesh, topology, params.weights)),
        Method::Gradient => Box::new(gradient::Gradient::new(mesh, topology)),
    }
}

/// What one deformation did.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub solution: Solution,
    /// Largest distance between a constrained vertex and its target.
    pub max_constraint_error: f64,
    /// Whether a factorization was made for this deformation: by the
    /// [`Deformer::preprocess`] since the previous deformation (which
    /// [`Deformer::deform`] runs itself).
    pub refactorized: bool,
    /// Seconds spent factorizing (0 when not refactorized).
    pub factorize_s: f64,
    /// Seconds spent solving.
    pub solve_s: f64,
}

/// CGAL-style deformation object: rest mesh, method, current positions.
pub struct Deformer {
    mesh: Arc<TriMesh>,
    topology: Arc<Topology>,
    params: Params,
    method: Box<dyn PreparedMethod>,
    current: Vec<[f64; 3]>,
    /// Seconds of the factorization made by `preprocess` since the last
    /// deformation, if one was made.
    factorized_s: Option<f64>,
    /// The neighbour sets of the last free parts that followed, kept while
    /// the free set stays the same (like the factorization for its key).
    followers: Option<Followers>,
}

impl Deformer {
    /// Precompute the method's operators on the rest mesh (no factorization yet).
    pub fn new(mesh: Arc<TriMesh>, topology: Arc<Topology>, params: Params) -> Self {
        let method = build_method(&mesh, &topology, &params);
        let current = mesh.positions.clone();
        Deformer {
            mesh,
            topology,
            params,
            method,
            current,
            factorized_s: None,
            followers: None,
        }
    }

    pub fn params(&self) -> &Params {
        &self.params
    }

    /// What a "part" is for the policy on parts nothing holds: a connected
    /// component, except for lse, where pieces joined to the rest at a
    /// single vertex are parts of their own (each has its own similarity,
    /// docs/algorithms.md §3.6).
    fn parts(&self) -> Connectivity {
        match self.params.method {
            Method::Lse => Connectivity::Edge,
            _ => Connectivity::Vertex,
        }
    }

    pub fn mesh(&self) -> &Arc<TriMesh> {
        &self.mesh
    }

    /// Current (last solved) positions, #V by 3.
    pub fn positions(&self) -> &[[f64; 3]] {
        &self.current
    }

    /// Resolve and check constraints against this mesh ([`Layout::resolve`]).
    /// The layout is compared once with the current factorization and
    /// remembers whether it fits, so the calls below need no comparison.
    pub fn layout(&self, c: &Constraints) -> Result<Layout, DeformError> {
        let mut layout = Layout::resolve_by(&self.mesh.positions, &self.topology, self.parts(), c)?;
        let system = self.method.system();
        if system.fits(&layout) {
            layout.set_stamp(system.stamp());
        }
        Ok(layout)
    }

    /// Whether [`preprocess`](Self::preprocess) would factorize for `layout`
    /// (its key differs from the prepared one, or nothing is prepared).
    pub fn needs_factorization(&self, layout: &Layout) -> bool {
        !self.method.system().fits(layout)
    }

    /// Factorize for `layout` if it needs it (CGAL's `preprocess`); returns
    /// whether it factorized. A failed factorization leaves nothing prepared.
    pub fn preprocess(&mut self, layout: &Layout) -> Result<bool, DeformError> {
        let t0 = Instant::now();
        let result = self.method.prepare(layout);
        match result {
            Ok(true) => self.factorized_s = Some(t0.elapsed().as_secs_f64()),
            Ok(false) => {}
            Err(_) => self.factorized_s = None,
        }
        result
    }

    /// Solve the prepared system for `layout`'s targets (CGAL's
    /// `deform(iterations, tolerance)`), starting iterative methods from the
    /// current positions, which become the solution.
    /// [`SolverError::NotPrepared`] unless [`preprocess`](Self::preprocess)
    /// was called with a layout of the same key. On error the current
    /// positions are unchanged.
    pub fn deform_prepared(
        &mut self,
        layout: &Layout,
        iterations: usize,
        tolerance: f64,
    ) -> Result<Outcome, DeformError> {
        let factorize_s = self.factorized_s.take();
        let t0 = Instant::now();
        let mut solution = match self
            .method
            .solve(layout, &self.current, iterations, tolerance)
        {
            Ok(s) => s,
            Err(e) => {
                if e == DeformError::Solver(SolverError::NotPrepared) {
                    // Nothing was solved: the factorization is still to report.
                    self.factorized_s = factorize_s;
                }
                return Err(e);
            }
        };
        self.follow(layout, &mut solution.positions);
        let solve_s = t0.elapsed().as_secs_f64();
        let max_constraint_error = layout.max_error(&solution.positions);
        self.current.clone_from(&solution.positions);
        Ok(Outcome {
            solution,
            max_constraint_error,
            refactorized: factorize_s.is_some(),
            factorize_s: factorize_s.unwrap_or(0.0),
            solve_s,
        })
    }

    /// Move the parts of `positions` that follow (docs/algorithms.md §1.5),
    /// building their neighbour sets when the free set changed. Nothing to
    /// do, and no cost, when no part follows.
    fn follow(&mut self, layout: &Layout, positions: &mut [[f64; 3]]) {
        let free = layout.following_components();
        if free.is_empty() {
            return;
        }
        let parts = self.parts();
        let rest = &self.mesh.positions;
        let followers = match &mut self.followers {
            Some(f) if f.fits(free) => f,
            slot => slot.insert(Followers::build(rest, &self.topology, parts, free)),
        };
        followers.apply(rest, positions);
    }

    /// [`preprocess`](Self::preprocess) and
    /// [`deform_prepared`](Self::deform_prepared) with the iterations and
    /// tolerance of [`Params`].
    pub fn deform_layout(&mut self, layout: &Layout) -> Result<Outcome, DeformError> {
        self.preprocess(layout)?;
        let Params {
            iterations,
            tolerance,
            ..
        } = self.params;
        self.deform_prepared(layout, iterations, tolerance)
    }

    /// Resolve `c`, factorize if needed and solve with the iterations and
    /// tolerance of [`Params`]. On error the current positions are unchanged.
    pub fn deform(&mut self, c: &Constraints) -> Result<Outcome, DeformError> {
        let layout = self.layout(c)?;
        self.deform_layout(&layout)
    }

    /// Continue from `positions` (#V by 3, e.g. a solution acknowledged
    /// before a restart): the next iterative solve starts there. Refused
    /// (returns `false`, nothing changes) for a wrong length or a non-finite
    /// coordinate.
    pub fn set_positions(&mut self, positions: &[[f64; 3]]) -> bool {
        let ok = positions.len() == self.current.len()
            && positions.iter().flatten().all(|c| c.is_finite());
        if ok {
            self.current.copy_from_slice(positions);
        }
        ok
    }

    /// Forget the current solution: iterative methods restart from rest.
    pub fn reset(&mut self) {
        self.current.clone_from(&self.mesh.positions);
    }

    /// Refuse later factorizations whose factor values would exceed `bytes`
    /// (a memory budget; checked after the symbolic analysis, before the
    /// numeric factor is allocated). The current factorization is kept.
    pub fn set_factor_limit(&mut self, bytes: usize) {
        self.method.set_factor_limit(bytes);
    }

    /// Bytes held by the prepared system.
    pub fn factor_bytes(&self) -> usize {
        self.method.factor_bytes()
    }

    /// Bytes of the session's engine state beyond the factorization: the
    /// method's operators and buffers, the current positions and the
    /// free-part neighbour sets.
    pub fn state_bytes(&self) -> usize {
        self.method.state_bytes()
            + footprint::Footprint::heap_bytes(&self.current)
            + self.followers.as_ref().map_or(0, Followers::heap_bytes)
    }

    /// Everything the deformer holds: [`factor_bytes`](Self::factor_bytes)
    /// plus [`state_bytes`](Self::state_bytes).
    pub fn bytes(&self) -> usize {
        self.factor_bytes() + self.state_bytes()
    }

    /// Stored values of the factor, 0 before the first factorization.
    pub fn factor_len(&self) -> usize {
        self.method.factor_len()
    }
}
