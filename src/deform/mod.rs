//! The deformation engine: operators, the factorize-once solver, constraints
//! and one file per method. Plain Rust: no tokio, no HTTP.
//!
//! The object API follows CGAL's `Surface_mesh_deformation`: a [`Deformer`] is
//! built once on a rest mesh (operators are precomputed), constraints (ROI,
//! anchors, handles) are resolved into a [`Layout`], and
//! [`Deformer::deform`] prepares the system (factorizing only when the
//! constrained set or a weight changed) and solves.
//!
//! Methods (ALGORITHMS.md §2-4):
//! - [`laplacian`]: naive Laplacian editing, uniform or cotangent weights;
//! - [`lse`]: Laplacian surface editing with linearised similarity transforms
//!   (Sorkine et al. 2004), a coupled 3n×3n system;
//! - [`arap`]: as-rigid-as-possible local/global iterations (Sorkine & Alexa 2007);
//! - [`gradient`]: deformation gradients in Poisson form with per-face target
//!   transformations (Sumner & Popović 2004; Botsch et al. 2006), whose
//!   rotations [`rotation_field`] propagates from anchors (Popa et al. 2006;
//!   docs/algorithms.md §5).

pub mod anchor_rotation;
pub mod arap;
pub mod constraints;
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

pub use constraints::{ConstraintError, Constraints, Layout, LayoutKey, Role};
pub use solver::SolverError;

use crate::mesh::{Topology, TriMesh};

/// Deformation method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    Laplacian,
    Lse,
    Arap,
    Gradient,
}

/// Edge weights of the Laplacian.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Weights {
    Cotangent,
    Uniform,
}

/// Method parameters.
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
    /// methods: their quadratic energy), when defined.
    pub energy: Option<f64>,
    /// Iterations run (1 for the linear methods).
    pub iterations: usize,
}

/// A method with its precomputed operators and, once prepared, its factorized system.
///
/// `prepare` must be called with a layout before `solve` is called with a
/// layout of the same [`Layout::key`].
pub trait PreparedMethod: Send {
    /// Make the system match `layout`. Returns `true` when it (re)factorized,
    /// `false` when the current factorization already fits (same key).
    fn prepare(&mut self, layout: &Layout) -> Result<bool, DeformError>;

    /// Solve for the layout's targets. `initial` (#V by 3) is the starting
    /// point of iterative methods (the previous solution or the rest mesh).
    fn solve(&mut self, layout: &Layout, initial: &[[f64; 3]]) -> Result<Solution, DeformError>;

    /// Bytes held by the factorization and the prepared system.
    fn factor_bytes(&self) -> usize;

    /// Refuse later factorizations whose factor values exceed `bytes`
    /// ([`SolverError::TooLarge`], detected before allocating them).
    fn set_factor_limit(&mut self, bytes: usize);

    /// Stored values of the factor (nnz(L) for a simplicial factor), 0 before `prepare`.
    fn factor_len(&self) -> usize;
}

/// Build the method object for `params` on a rest mesh.
pub fn build_method(
    mesh: &TriMesh,
    topology: &Topology,
    params: &Params,
) -> Box<dyn PreparedMethod> {
    match params.method {
        Method::Laplacian => Box::new(laplacian::Laplacian::new(mesh, topology, params.weights)),
        Method::Lse => Box::new(lse::Lse::new(mesh, topology, params.weights)),
        Method::Arap => Box::new(arap::Arap::with_weights(
            mesh,
            topology,
            params.weights,
            params.iterations,
            params.tolerance,
        )),
        Method::Gradient => Box::new(gradient::Gradient::new(mesh, topology)),
    }
}

/// What one [`Deformer::deform`] call did.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub solution: Solution,
    /// Largest distance between a constrained vertex and its target.
    pub max_constraint_error: f64,
    /// Whether this call factorized.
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
        }
    }

    pub fn params(&self) -> &Params {
        &self.params
    }

    pub fn mesh(&self) -> &Arc<TriMesh> {
        &self.mesh
    }

    /// Current (last solved) positions, #V by 3.
    pub fn positions(&self) -> &[[f64; 3]] {
        &self.current
    }

    /// Resolve constraints against this mesh.
    pub fn layout(&self, c: &Constraints) -> Result<Layout, DeformError> {
        Ok(Layout::resolve(&self.mesh.positions, &self.topology, c)?)
    }

    /// Prepare (factorizing only if the layout's key changed) and solve,
    /// starting iterative methods from the current positions. On error the
    /// current positions are unchanged.
    pub fn deform(&mut self, c: &Constraints) -> Result<Outcome, DeformError> {
        let layout = self.layout(c)?;
        self.deform_layout(&layout)
    }

    /// [`deform`](Self::deform) for an already resolved layout.
    pub fn deform_layout(&mut self, layout: &Layout) -> Result<Outcome, DeformError> {
        let t0 = Instant::now();
        let refactorized = self.method.prepare(layout)?;
        let t1 = Instant::now();
        let solution = self.method.solve(layout, &self.current)?;
        let t2 = Instant::now();
        let max_constraint_error = layout.max_error(&solution.positions);
        self.current.clone_from(&solution.positions);
        Ok(Outcome {
            solution,
            max_constraint_error,
            refactorized,
            factorize_s: if refactorized {
                (t1 - t0).as_secs_f64()
            } else {
                0.0
            },
            solve_s: (t2 - t1).as_secs_f64(),
        })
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

    pub fn factor_len(&self) -> usize {
        self.method.factor_len()
    }
}
