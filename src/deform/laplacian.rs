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
//! only in degenerate faces) has no distortion energy; it would make `Q`
//! singular. Such a vertex is eliminated: it stays at rest when free, goes to
//! its target when it is a soft handle (the exact minimiser of its only
//! energy term), and takes its prescribed value when known.

use faer::sparse::linalg::matmul::sparse_sparse_matmul;
use faer::{Mat, Par};

use crate::deform::operators::{cotangent_laplacian, uniform_laplacian};
use crate::deform::prepared::KeyedSystem;
use crate::deform::solver::{FixedQuadratic, SolverError, SparseMatrix};
use crate::deform::{DeformError, Layout, PreparedMethod, Solution, Weights};
use crate::mesh::{Topology, TriMesh};

/// Where the value of an eliminated unknown comes from at solve time.
#[derive(Debug, Clone, Copy)]
enum Source {
    /// Row of `layout.known_values`.
    Known(usize),
    /// Row of `layout.soft_targets` (a soft handle on a vertex without energy).
    Soft(usize),
    /// The rest position of this vertex (a free vertex without energy).
    Rest(usize),
}

/// How the prepared layout maps onto the solver's unknowns.
struct Mapping {
    /// One per eliminated vertex (the layout's known set plus energy-less vertices).
    sources: Vec<Source>,
    /// Rows of `layout.soft_targets` for the soft entries given to the solver.
    soft_rows: Vec<usize>,
    /// #eliminated by 3 and #soft by 3 buffers filled at each solve.
    known_buf: Mat<f64>,
    soft_buf: Mat<f64>,
}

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
    system: KeyedSystem,
    /// O(#constrained), left out of `factor_bytes` (which thus equals the
    /// limit check).
    mapping: Option<Mapping>,
    /// #V by 3 solve output and residual buffers.
    x: Mat<f64>,
    resid: Mat<f64>,
}

impl std::fmt::Debug for Laplacian {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Laplacian")
            .field("weights", &self.weights)
            .field("n", &self.rest.len())
            .field("prepared", &self.mapping.is_some())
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
        let energyless = (0..n)
            .map(|c| l.val_of_col(c).iter().all(|&v| v == 0.0))
            .collect();
        Laplacian {
            weights,
            rest,
            l,
            q,
            delta,
            b,
            energyless,
            system: KeyedSystem::default(),
            mapping: None,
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
        self.system.quadratic()
    }

    /// How many symbolic analyses (new eliminated sets) were done so far.
    pub fn symbolic_analyses(&self) -> usize {
        self.system.analyses()
    }

    /// How many numeric factorizations were done so far (analyses included).
    pub fn numeric_factorizations(&self) -> usize {
        self.system.factorizations()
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

    fn system(&self) -> &KeyedSystem {
        &self.system
    }

    fn system_mut(&mut self) -> &mut KeyedSystem {
        &mut self.system
    }

    fn factorize(&mut self, layout: &Layout) -> Result<(), DeformError> {
        let n = self.rest.len();
        let (lknown, lsoft) = (layout.known(), layout.soft());
        // Eliminated set: the layout's known vertices plus energy-less ones.
        let mut known = Vec::with_capacity(lknown.len());
        let mut sources = Vec::with_capacity(lknown.len());
        let mut soft = Vec::with_capacity(lsoft.len());
        let mut soft_rows = Vec::with_capacity(lsoft.len());
        let (mut kp, mut sp) = (0, 0);
        for v in 0..n {
            let in_known = lknown.get(kp) == Some(&v);
            let in_soft = lsoft.get(sp).map(|s| s.0) == Some(v);
            if in_known {
                known.push(v);
                sources.push(Source::Known(kp));
            } else if self.energyless[v] {
                known.push(v);
                sources.push(if in_soft {
                    Source::Soft(sp)
                } else {
                    Source::Rest(v)
                });
            } else if in_soft {
                soft.push(lsoft[sp]);
                soft_rows.push(sp);
            }
            kp += usize::from(in_known);
            sp += usize::from(in_soft);
        }
        self.mapping = None;
        self.system
            .rebuild(layout, &self.q, &known, &soft, Some(1.0))?;
        self.mapping = Some(Mapping {
            known_buf: Mat::zeros(known.len(), 3),
            soft_buf: Mat::zeros(soft_rows.len(), 3),
            sources,
            soft_rows,
        });
        Ok(())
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
        let p = self.mapping.as_mut().ok_or(SolverError::NotPrepared)?;
        let (known_values, soft_targets) = (layout.known_values(), layout.soft_targets());
        for (row, src) in p.sources.iter().enumerate() {
            for d in 0..3 {
                p.known_buf[(row, d)] = match *src {
                    Source::Known(k) => known_values[(k, d)],
                    Source::Soft(s) => soft_targets[(s, d)],
                    Source::Rest(v) => self.rest[v][d],
                };
            }
        }
        for (row, &s) in p.soft_rows.iter().enumerate() {
            for d in 0..3 {
                p.soft_buf[(row, d)] = soft_targets[(s, d)];
            }
        }
        self.system.solve(
            layout,
            self.b.as_ref(),
            p.known_buf.as_ref(),
            p.soft_buf.as_ref(),
            initial,
            self.x.as_mut(),
        )?;
        // E = ‖Lx − δ‖² + w Σ |x_s − t_s|² (the soft term as LSE and ARAP report it).
        let distortion = self.energy();
        let positions = (0..self.x.nrows())
            .map(|i| [self.x[(i, 0)], self.x[(i, 1)], self.x[(i, 2)]])
            .collect();
        Ok(Solution::linear(layout, positions, distortion))
    }
}
