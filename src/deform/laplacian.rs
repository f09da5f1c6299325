//! Naive Laplacian editing (docs/algorithms.md §2; CSE 554 lecture "Laplacian
//! Deformation"; the baseline of Sorkine et al. 2004).
//!
//! Energy, per coordinate d ∈ {x, y, z} (one n×n matrix for all three):
//!
//! `E(x) = ‖L x − δ‖² + w Σ_{s ∈ soft} |x_s − t_s|²`,  `δ = L x_rest`,
//!
//! with hard handles and vertices held at rest eliminated (`x_k = Y`). `L` is
//! the cotangent Laplacian (unclamped: `LᵀL` is PSD for any weights, so no
//! clamping is needed for definiteness) or the uniform Laplacian. The normal
//! equations are those of [`FixedQuadratic`] with `Q = LᵀL`, `B = Lᵀδ`, and
//! the soft weight `w` of [`Layout::soft`] entered as its diagonal weight:
//! `FixedQuadratic` minimises `½xᵀQx − xᵀB + ½Σ w|x_s − t_s|²`, which is `½E`
//! up to a constant, so `w` multiplies the squared distance in `E` directly
//! (the lecture's `w²`, docs/algorithms.md §1.4).
//!
//! `Q`, `B` and `δ` depend only on the rest mesh and are computed once in
//! [`Laplacian::new`]. [`PreparedMethod::prepare`] factorizes only when the
//! layout's key changes, and reuses the symbolic analysis when only the soft
//! weights or soft set changed. A solve is one back-substitution for the
//! three columns.
//!
//! Policy: a vertex whose Laplacian column is entirely zero (in no face, or
//! only in degenerate faces) has no distortion energy; it is eliminated
//! ([`crate::deform::elimination`]).

use faer::sparse::linalg::matmul::sparse_sparse_matmul;
use faer::{Mat, Par};

use crate::deform::elimination::{rows, zero_columns, EliminatedSystem};
use crate::deform::footprint;
use crate::deform::operators::{cotangent_laplacian, uniform_laplacian};
use crate::deform::prepared::KeyedSystem;
use crate::deform::solver::{FixedQuadratic, SparseMatrix};
use crate::deform::{DeformError, Layout, PreparedMethod, Solution, Weights};
use crate::mesh::{Topology, TriMesh};

/// Naive Laplacian editing with precomputed `Q = LᵀL`, `B = Lᵀδ`.
pub struct Laplacian {
    weights: Weights,
    rest: Vec<[f64; 3]>,
    /// #V by #V Laplacian (cotangent or uniform).
    l: SparseMatrix,
    /// #V by #V `LᵀL` (full symmetric storage).
    q: SparseMatrix,
    /// #V by 3 rest Laplacian coordinates `δ = L x_rest`.
    delta: Mat<f64>,
    /// #V by 3 `B = Lᵀδ`.
    b: Mat<f64>,
    /// Vertices with a zero Laplacian column (no energy).
    energyless: Vec<bool>,
    solver: EliminatedSystem,
    /// #V by 3 solve output and residual buffers.
    x: Mat<f64>,
    resid: Mat<f64>,
}

impl std::fmt::Debug for Laplacian {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Laplacian")
            .field("weights", &self.weights)
            .field("n", &self.rest.len())
            .field("prepared", &self.solver.system.quadratic().is_some())
            .finish()
    }
}

/// `out = A x` for a sparse #R by #C `a` and a dense #C by 3 `x` (out: #R by 3).
fn spmm(a: &SparseMatrix, x: &Mat<f64>, out: &mut Mat<f64>) {
    out.fill(0.0);
    for c in 0..a.ncols() {
        for (&r, &v) in a.row_idx_of_col_raw(c).iter().zip(a.val_of_col(c)) {
            for d in 0..x.ncols() {
                out[(r, d)] += v * x[(c, d)];
            }
        }
    }
}

impl Laplacian {
    /// Build `L` (cotangent, unclamped, or uniform), `δ = L x_rest`,
    /// `Q = LᵀL` and `B = Lᵀδ` on the rest mesh (#V by 3 positions).
    pub fn new(mesh: &TriMesh, _topology: &Topology, weights: Weights) -> Self {
        let n = mesh.positions.len();
        let l = match weights {
            Weights::Cotangent => cotangent_laplacian(mesh, false),
            Weights::Uniform => uniform_laplacian(mesh),
        };
        // The cotangent Laplacian is symmetric (Lᵀ = L); only the uniform one
        // needs an explicit transpose.
        let transposed = match weights {
            Weights::Cotangent => None,
            Weights::Uniform => Some(
                l.as_ref()
                    .transpose()
                    .to_col_major()
                    .expect("transposing allocates only"),
            ),
        };
        let lt = transposed.as_ref().unwrap_or(&l);
        let q = sparse_sparse_matmul(lt.as_ref(), l.as_ref(), 1.0, Par::Seq)
            .expect("the product of two in-range sparse matrices allocates only");
        let rest = mesh.positions.clone();
        let xr = Mat::from_fn(n, 3, |i, d| rest[i][d]);
        let mut delta = Mat::zeros(n, 3);
        spmm(&l, &xr, &mut delta);
        let mut b = Mat::zeros(n, 3);
        spmm(lt, &delta, &mut b);
        let energyless = zero_columns(&l);
        Laplacian {
            weights,
            rest,
            l,
            q,
            delta,
            b,
            energyless,
            solver: EliminatedSystem::default(),
            x: Mat::zeros(n, 3),
            resid: Mat::zeros(n, 3),
        }
    }

    /// The #V by #V Laplacian used.
    pub fn operator(&self) -> &SparseMatrix {
        &self.l
    }

    /// The #V by #V system matrix `Q = LᵀL` before elimination.
    pub fn normal_matrix(&self) -> &SparseMatrix {
        &self.q
    }

    /// The prepared system, if any.
    pub fn quadratic(&self) -> Option<&FixedQuadratic> {
        self.solver.system.quadratic()
    }

    /// How many symbolic analyses (new eliminated sets) were done so far.
    pub fn symbolic_analyses(&self) -> usize {
        self.solver.system.analyses()
    }

    /// How many numeric factorizations were done so far (analyses included).
    pub fn numeric_factorizations(&self) -> usize {
        self.solver.system.factorizations()
    }

    /// The `‖L x − δ‖²` of the buffered solution.
    fn energy(&mut self) -> f64 {
        spmm(&self.l, &self.x, &mut self.resid);
        let mut e = 0.0;
        for d in 0..3 {
            for i in 0..self.x.nrows() {
                let r = self.resid[(i, d)] - self.delta[(i, d)];
                e += r * r;
            }
        }
        e
    }
}

impl PreparedMethod for Laplacian {
    fn vertex_count(&self) -> usize {
        self.rest.len()
    }

    fn state_bytes(&self) -> usize {
        footprint::total(&[
            &self.rest,
            &self.l,
            &self.q,
            &self.delta,
            &self.b,
            &self.energyless,
            &self.x,
            &self.resid,
        ])
    }

    fn system(&self) -> &KeyedSystem {
        &self.solver.system
    }

    fn system_mut(&mut self) -> &mut KeyedSystem {
        &mut self.solver.system
    }

    fn factorize(&mut self, layout: &Layout) -> Result<(), DeformError> {
        self.solver.factorize(layout, &self.q, &self.energyless)
    }

    /// One back-substitution (two with a projection); `iterations` and
    /// `tolerance` are not used (the energy is quadratic), `initial` only for
    /// the depth gauge of projected vertices.
    fn solve(
        &mut self,
        layout: &Layout,
        initial: &[[f64; 3]],
        _iterations: usize,
        _tolerance: f64,
    ) -> Result<Solution, DeformError> {
        self.solver.solve_into(
            layout,
            self.b.as_ref(),
            &self.rest,
            initial,
            self.x.as_mut(),
        )?;
        // E = ‖Lx − δ‖² + w Σ |x_s − t_s|² (the soft term as LSE and ARAP report it).
        let distortion = self.energy();
        let positions = rows(&self.x);
        Ok(Solution::linear(layout, positions, distortion))
    }
}
