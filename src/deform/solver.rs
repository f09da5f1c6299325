//! The factorize-once sparse solver: a thin wrapper over faer's low-level sparse
//! Cholesky, and quadratic minimisation with fixed and soft-weighted unknowns.
//!
//! [`Cholesky`] keeps the symbolic analysis (AMD ordering, elimination tree),
//! the numeric factor values and the workspace, so refactorizing with new
//! values on the same pattern allocates nothing, and solving the x, y, z
//! columns is one call. faer runs sequentially (`Par::Seq`): on small core
//! counts its parallel solve is much slower (docs/crates.md §1); the service
//! parallelises across sessions instead.
//!
//! [`FixedQuadratic`] is libigl's `min_quad_with_fixed` idea (docs/algorithms.md
//! §1.4): minimise `1/2 xᵀQx − xᵀB + 1/2 Σ_s w_s |x_s − t_s|²` subject to
//! `x_k = Y` for the *known* unknowns. Known unknowns are eliminated
//! (`(Q_uu + W) x_u = B_u + W t − Q_uk Y`), which keeps the system symmetric
//! so Cholesky applies; soft unknowns only add to the diagonal, so a new soft
//! set or new soft weights reuse the symbolic analysis.

use std::sync::Arc;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMat, SparseColMatRef, Triplet};
use faer::{Conj, Mat, MatMut, MatRef, Par, Side};
use thiserror::Error;

/// Sparse matrix type used throughout the engine (column-compressed, f64).
pub type SparseMatrix = SparseColMat<usize, f64>;

/// Why a system could not be factorized or solved.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SolverError {
    #[error("the system matrix is not positive definite (an unconstrained part of the mesh?)")]
    NotPositiveDefinite,
    #[error("sparse matrix construction failed: {0}")]
    Construction(String),
    #[error("{0}")]
    Unsupported(String),
    #[error("the solution is not finite")]
    NonFinite,
    /// The prepared system would need more memory than allowed: factor
    /// values, workspace and assembled matrices, known after the symbolic
    /// analysis and before the factor is allocated.
    #[error("the factorization needs {needed} bytes; the limit is {limit}")]
    TooLarge { needed: usize, limit: usize },
    /// A solve was asked for a layout the system was not prepared for.
    #[error("the system was not prepared for these constraints")]
    NotPrepared,
    /// Inputs whose sizes or indices do not fit the system.
    #[error("inconsistent shapes: {0}")]
    Shape(String),
}

/// Build a square sparse matrix from triplets; duplicates are summed.
pub fn sparse_from_triplets(
    nrows: usize,
    ncols: usize,
    triplets: &[Triplet<usize, usize, f64>],
) -> Result<SparseMatrix, SolverError> {
    SparseColMat::try_new_from_triplets(nrows, ncols, triplets)
        .map_err(|e| SolverError::Construction(format!("{e:?}")))
}

/// Symbolic analysis of a symmetric sparsity pattern, shareable between
/// factorizations of matrices with that pattern.
#[derive(Debug, Clone)]
pub struct Symbolic(Arc<SymbolicCholesky<usize>>);

/// Which factor layout to ask faer for.
///
/// A simplicial factor is slower to compute but faster to solve with than a
/// supernodal one on these mesh systems (measured on bunny, 34,834 vertices:
/// ARAP's cotangent system factorizes in 93 ms instead of 47 ms and solves
/// ten ARAP iterations in 112 ms instead of 144 ms; LᵀL factorizes in 608 ms
/// instead of 159 ms for a 9.8 ms instead of 19.5 ms solve). Systems solved
/// many times per factorization (ARAP: every iteration of every request)
/// take [`Simplicial`](FactorLayout::Simplicial); one-solve-per-request
/// systems leave the choice to faer.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum FactorLayout {
    /// faer's choice by its flop-ratio heuristic.
    #[default]
    Auto,
    /// Always simplicial.
    Simplicial,
}

impl Symbolic {
    /// Analyse the pattern of the symmetric matrix `a` (its lower triangle is read).
    pub fn analyze(
        a: SparseColMatRef<'_, usize, f64>,
        layout: FactorLayout,
    ) -> Result<Self, SolverError> {
        let threshold = match layout {
            FactorLayout::Auto => SupernodalThreshold::AUTO,
            FactorLayout::Simplicial => SupernodalThreshold::FORCE_SIMPLICIAL,
        };
        let sym = factorize_symbolic_cholesky(
            a.symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: threshold,
                ..Default::default()
            },
        )
        .map_err(|e| SolverError::Construction(format!("{e:?}")))?;
        Ok(Symbolic(Arc::new(sym)))
    }

    /// Number of stored values of the factor (nnz(L) for a simplicial factor,
    /// the dense supernode blocks for a supernodal one).
    pub fn factor_len(&self) -> usize {
        self.0.len_val()
    }
}

/// A numeric sparse LLᵀ factorization with its workspace.
pub struct Cholesky {
    symbolic: Symbolic,
    values: Vec<f64>,
    work: MemBuffer,
}

impl std::fmt::Debug for Cholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cholesky")
            .field("n", &self.n())
            .field("factor_len", &self.values.len())
            .finish()
    }
}

/// Right-hand-side columns the workspace is sized for (x, y, z).
const MAX_RHS: usize = 3;

/// Workspace of a numeric factorization or a solve of up to [`MAX_RHS`]
/// columns, for one symbolic analysis.
fn workspace(sym: &SymbolicCholesky<usize>) -> StackReq {
    StackReq::any_of(&[
        sym.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        sym.solve_in_place_scratch::<f64>(MAX_RHS, Par::Seq),
    ])
}

impl Cholesky {
    /// Factorize the symmetric positive definite `a` (lower triangle read)
    /// using a previously computed analysis of its pattern.
    pub fn factorize(
        symbolic: Symbolic,
        a: SparseColMatRef<'_, usize, f64>,
    ) -> Result<Self, SolverError> {
        let mut this = Self::allocate(symbolic);
        this.refactorize(a)?;
        Ok(this)
    }

    /// Factor storage and workspace for `symbolic`, not yet factorized.
    fn allocate(symbolic: Symbolic) -> Self {
        Cholesky {
            values: vec![0.0; symbolic.0.len_val()],
            work: MemBuffer::new(workspace(&symbolic.0)),
            symbolic,
        }
    }

    /// Recompute the numeric factor for new values on the same pattern.
    /// Allocates nothing.
    pub fn refactorize(&mut self, a: SparseColMatRef<'_, usize, f64>) -> Result<(), SolverError> {
        let sym = &self.symbolic.0;
        sym.factorize_numeric_llt::<f64>(
            &mut self.values,
            a,
            Side::Lower,
            LltRegularization::default(),
            Par::Seq,
            MemStack::new(&mut self.work),
            Default::default(),
        )
        .map(|_| ())
        .map_err(|_| SolverError::NotPositiveDefinite)
    }

    /// Solve `A X = rhs` in place for up to three right-hand-side columns.
    pub fn solve_in_place(&mut self, mut rhs: MatMut<'_, f64>) {
        let llt = LltRef::new(&self.symbolic.0, &self.values);
        for chunk in 0..rhs.ncols().div_ceil(MAX_RHS) {
            let c0 = chunk * MAX_RHS;
            let c1 = (c0 + MAX_RHS).min(rhs.ncols());
            llt.solve_in_place_with_conj(
                Conj::No,
                rhs.rb_mut().subcols_mut(c0, c1 - c0),
                Par::Seq,
                MemStack::new(&mut self.work),
            );
        }
    }

    pub fn n(&self) -> usize {
        self.symbolic.0.nrows()
    }

    pub fn symbolic(&self) -> &Symbolic {
        &self.symbolic
    }

    /// Bytes held by the numeric factor and its workspace.
    pub fn bytes(&self) -> usize {
        self.values.len() * std::mem::size_of::<f64>() + self.work.len()
    }
}

use faer::reborrow::ReborrowMut;

/// Sentinel for "this unknown is known" in the unknown-local index map.
const KNOWN: u32 = u32::MAX;

/// `min 1/2 xᵀQx − xᵀB + 1/2 Σ_s w_s |x_s − t_s|²  s.t.  x_k = Y`, prefactorized.
///
/// Shapes: `Q` is #N by #N symmetric (full storage), `known` the #K fixed
/// unknowns, `soft` the #S (unknown, weight) pairs. A solve takes `B` (#N by
/// c), `Y` (#K by c) and the soft targets `T` (#S by c) and returns all #N by c
/// values, known ones included. Soft entries on known unknowns have no effect.
pub struct FixedQuadratic {
    n: usize,
    known: Vec<usize>,
    /// #N: position among the free unknowns, or `KNOWN`.
    local: Vec<u32>,
    /// free-local -> global index.
    free: Vec<usize>,
    /// `Q_uu` without soft weights; `system` is this plus the soft diagonal.
    base: SparseMatrix,
    system: SparseMatrix,
    /// Position of each free unknown's diagonal entry in `system`'s values.
    diag_pos: Vec<usize>,
    /// (free-local row, position in `known`, Q value) for `Q_uk`.
    coupling: Vec<(u32, u32, f64)>,
    soft: Vec<(usize, f64)>,
    factor: Cholesky,
    rhs: Mat<f64>,
}

impl std::fmt::Debug for FixedQuadratic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FixedQuadratic")
            .field("n", &self.n)
            .field("known", &self.known.len())
            .field("soft", &self.soft.len())
            .finish()
    }
}

impl FixedQuadratic {
    /// Analyse, assemble and factorize for the given known set and soft weights.
    ///
    /// `known` must be sorted and free of duplicates. Every free unknown gets
    /// a structural diagonal entry, so any later soft set fits the pattern.
    pub fn new(
        q: SparseColMatRef<'_, usize, f64>,
        known: &[usize],
        soft: &[(usize, f64)],
    ) -> Result<Self, SolverError> {
        Self::with_layout(q, known, soft, FactorLayout::Auto, usize::MAX)
    }

    /// As [`new`](Self::new), with the factor layout chosen by the caller, and
    /// refusing ([`SolverError::TooLarge`]) a system that would take more than
    /// `max_factor_bytes` (as [`bytes`](Self::bytes) counts them).
    pub fn with_layout(
        q: SparseColMatRef<'_, usize, f64>,
        known: &[usize],
        soft: &[(usize, f64)],
        layout: FactorLayout,
        max_factor_bytes: usize,
    ) -> Result<Self, SolverError> {
        let n = q.nrows();
        if q.ncols() != n {
            return Err(SolverError::Shape(format!(
                "Q is {} by {}, not square",
                q.nrows(),
                q.ncols()
            )));
        }
        if !known.windows(2).all(|w| w[0] < w[1]) || known.last().is_some_and(|&k| k >= n) {
            return Err(SolverError::Shape(format!(
                "the known unknowns must be sorted, distinct and below {n}"
            )));
        }
        check_soft(soft, n)?;
        let mut local = vec![0u32; n];
        for &k in known {
            local[k] = KNOWN;
        }
        let mut free = Vec::with_capacity(n - known.len());
        for (i, l) in local.iter_mut().enumerate() {
            if *l != KNOWN {
                *l = free.len() as u32;
                free.push(i);
            }
        }
        let mut known_pos = vec![KNOWN; n];
        for (p, &k) in known.iter().enumerate() {
            known_pos[k] = p as u32;
        }

        let mut triplets = Vec::with_capacity(q.compute_nnz() + free.len());
        let mut coupling = Vec::new();
        for col in 0..n {
            let rows = q.row_idx_of_col_raw(col);
            let vals = q.val_of_col(col);
            for (&row, &v) in rows.iter().zip(vals) {
                match (local[row], local[col]) {
                    (KNOWN, _) => {}
                    (r, KNOWN) => coupling.push((r, known_pos[col], v)),
                    (r, c) => triplets.push(Triplet::new(r as usize, c as usize, v)),
                }
            }
        }
        for i in 0..free.len() {
            triplets.push(Triplet::new(i, i, 0.0));
        }
        let base = sparse_from_triplets(free.len(), free.len(), &triplets)?;
        let diag_pos = diagonal_positions(base.as_ref());
        let symbolic = Symbolic::analyze(base.as_ref(), layout)?;
        // What `bytes()` will account, known before the factor is allocated.
        let needed = system_bytes(
            symbolic.factor_len(),
            workspace(&symbolic.0).size_bytes(),
            &base,
            coupling.len(),
            n,
        );
        if needed > max_factor_bytes {
            return Err(SolverError::TooLarge {
                needed,
                limit: max_factor_bytes,
            });
        }
        let system = base.clone();
        // Factorized right below by `set_soft`.
        let factor = Cholesky::allocate(symbolic);
        let mut this = FixedQuadratic {
            n,
            known: known.to_vec(),
            rhs: Mat::zeros(free.len(), 0),
            local,
            free,
            base,
            system,
            diag_pos,
            coupling,
            soft: Vec::new(),
            factor,
        };
        this.set_soft(soft)?;
        Ok(this)
    }

    /// A second system on the same known set, pattern and symbolic analysis
    /// with its own soft set (and its own numeric factor): the depth system of
    /// a projection, whose soft weights differ from the in-view ones. Refused
    /// ([`SolverError::TooLarge`]) when it would need more than
    /// `max_factor_bytes`.
    pub fn sibling(
        &self,
        soft: &[(usize, f64)],
        max_factor_bytes: usize,
    ) -> Result<Self, SolverError> {
        let needed = self.bytes();
        if needed > max_factor_bytes {
            return Err(SolverError::TooLarge {
                needed,
                limit: max_factor_bytes,
            });
        }
        let mut twin = FixedQuadratic {
            n: self.n,
            known: self.known.clone(),
            local: self.local.clone(),
            free: self.free.clone(),
            base: self.base.clone(),
            system: self.system.clone(),
            diag_pos: self.diag_pos.clone(),
            coupling: self.coupling.clone(),
            soft: Vec::new(),
            factor: Cholesky::allocate(self.factor.symbolic.clone()),
            rhs: Mat::zeros(self.free.len(), 0),
        };
        twin.set_soft(soft)?;
        Ok(twin)
    }

    /// Mean of the diagonal of `Q_uu` (the scale a gauge weight is taken
    /// relative to); 1 when there is no free unknown.
    pub fn mean_diagonal(&self) -> f64 {
        let vals = self.base.val();
        let n = self.diag_pos.len();
        if n == 0 {
            return 1.0;
        }
        self.diag_pos.iter().map(|&p| vals[p].abs()).sum::<f64>() / n as f64
    }

    /// Replace the soft set and weights: numeric refactorization only, the
    /// symbolic analysis is kept (the pattern does not change).
    /// Refused ([`SolverError::Shape`]) for an unknown `>= n`.
    pub fn set_soft(&mut self, soft: &[(usize, f64)]) -> Result<(), SolverError> {
        check_soft(soft, self.n)?;
        self.soft = soft.to_vec();
        let vals = self.system.val_mut();
        vals.copy_from_slice(self.base.val());
        for &(i, w) in &self.soft {
            if self.local[i] != KNOWN {
                vals[self.diag_pos[self.local[i] as usize]] += w;
            }
        }
        if self.free.is_empty() {
            return Ok(());
        }
        self.factor.refactorize(self.system.as_ref())
    }

    /// Solve for all unknowns. Shapes: `b` #N by c, `known_values` #K by c
    /// (in the order of `known`), `soft_targets` #S by c (in the order of the
    /// soft set last given). Writes #N by c into `out` (any strides), which is
    /// left untouched on error.
    pub fn solve_into(
        &mut self,
        b: MatRef<'_, f64>,
        known_values: MatRef<'_, f64>,
        soft_targets: MatRef<'_, f64>,
        mut out: MatMut<'_, f64>,
    ) -> Result<(), SolverError> {
        let c = b.ncols();
        let u = self.free.len();
        let shapes = [
            ("B", b.nrows(), b.ncols(), self.n),
            (
                "the known values",
                known_values.nrows(),
                known_values.ncols(),
                self.known.len(),
            ),
            (
                "the soft targets",
                soft_targets.nrows(),
                soft_targets.ncols(),
                self.soft.len(),
            ),
            ("the output", out.nrows(), out.ncols(), self.n),
        ];
        for (what, rows, cols, want) in shapes {
            if rows != want || cols != c {
                return Err(SolverError::Shape(format!(
                    "{what} is {rows} by {cols}; expected {want} by {c}"
                )));
            }
        }
        if self.rhs.ncols() != c {
            self.rhs = Mat::zeros(u, c);
        }
        for j in 0..c {
            for (l, &g) in self.free.iter().enumerate() {
                self.rhs[(l, j)] = b[(g, j)];
            }
        }
        for (s, &(i, w)) in self.soft.iter().enumerate() {
            let l = self.local[i];
            if l != KNOWN {
                for j in 0..c {
                    self.rhs[(l as usize, j)] += w * soft_targets[(s, j)];
                }
            }
        }
        for &(r, k, v) in &self.coupling {
            for j in 0..c {
                self.rhs[(r as usize, j)] -= v * known_values[(k as usize, j)];
            }
        }
        if u > 0 {
            self.factor.solve_in_place(self.rhs.as_mut());
        }
        if !(0..c).all(|j| self.rhs.col(j).iter().all(|x| x.is_finite())) {
            return Err(SolverError::NonFinite);
        }
        for j in 0..c {
            for (l, &g) in self.free.iter().enumerate() {
                out[(g, j)] = self.rhs[(l, j)];
            }
            for (p, &k) in self.known.iter().enumerate() {
                out[(k, j)] = known_values[(p, j)];
            }
        }
        Ok(())
    }

    /// [`solve_into`](Self::solve_into) into a new #N by c matrix.
    pub fn solve(
        &mut self,
        b: MatRef<'_, f64>,
        known_values: MatRef<'_, f64>,
        soft_targets: MatRef<'_, f64>,
    ) -> Result<Mat<f64>, SolverError> {
        let mut out = Mat::zeros(self.n, b.ncols());
        self.solve_into(b, known_values, soft_targets, out.as_mut())?;
        Ok(out)
    }

    /// The known unknowns, sorted.
    pub fn known(&self) -> &[usize] {
        &self.known
    }

    /// The soft set last given (entries on known unknowns have no effect).
    pub fn soft(&self) -> &[(usize, f64)] {
        &self.soft
    }

    pub fn n(&self) -> usize {
        self.n
    }

    pub fn symbolic(&self) -> &Symbolic {
        self.factor.symbolic()
    }

    /// Stored values of the factor (its nnz for a simplicial factor).
    pub fn factor_len(&self) -> usize {
        self.factor.symbolic().factor_len()
    }

    /// Bytes held by the factorization, the assembled system and the maps.
    pub fn bytes(&self) -> usize {
        system_bytes(
            self.factor.values.len(),
            self.factor.work.len(),
            &self.base,
            self.coupling.len(),
            self.n,
        )
    }
}

/// Refuse a soft set with an unknown outside `0..n`.
fn check_soft(soft: &[(usize, f64)], n: usize) -> Result<(), SolverError> {
    match soft.iter().find(|&&(i, _)| i >= n) {
        Some(&(i, _)) => Err(SolverError::Shape(format!(
            "soft unknown {i} is out of range ({n} unknowns)"
        ))),
        None => Ok(()),
    }
}

/// Bytes of a [`FixedQuadratic`]: factor values, workspace, the assembled
/// system twice (base and with soft weights), the coupling and the index maps.
fn system_bytes(
    factor_len: usize,
    work_bytes: usize,
    base: &SparseMatrix,
    coupling: usize,
    n: usize,
) -> usize {
    let mat = base.compute_nnz() * 16 + (base.ncols() + 1) * 8;
    factor_len * std::mem::size_of::<f64>() + work_bytes + 2 * mat + coupling * 16 + n * 12
}

fn diagonal_positions(a: SparseColMatRef<'_, usize, f64>) -> Vec<usize> {
    let col_ptr = a.col_ptr();
    (0..a.ncols())
        .map(|c| {
            let rows = a.row_idx_of_col_raw(c);
            let off = rows
                .iter()
                .position(|&r| r == c)
                .expect("a structural diagonal was inserted for every column");
            col_ptr[c] + off
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::linalg::solvers::Solve;

    /// A random sparse SPD matrix: a path-graph Laplacian plus a random
    /// positive diagonal and a few random couplings (diagonally dominant).
    fn random_spd(n: usize, seed: u64) -> SparseMatrix {
        let mut s = seed;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / ((1u64 << 53) as f64)
        };
        let mut t = Vec::new();
        let mut diag = vec![0.0; n];
        let mut add = |i: usize, j: usize, v: f64, t: &mut Vec<Triplet<usize, usize, f64>>| {
            t.push(Triplet::new(i, j, -v));
            t.push(Triplet::new(j, i, -v));
            diag[i] += v;
            diag[j] += v;
        };
        for i in 0..n - 1 {
            add(i, i + 1, 0.5 + rnd(), &mut t);
        }
        for _ in 0..n {
            let i = (rnd() * n as f64) as usize % n;
            let j = (rnd() * n as f64) as usize % n;
            if i != j {
                add(i, j, rnd(), &mut t);
            }
        }
        for (i, d) in diag.iter().enumerate() {
            t.push(Triplet::new(i, i, d + 0.1 + rnd()));
        }
        sparse_from_triplets(n, n, &t).unwrap()
    }

    fn dense(a: &SparseMatrix) -> Mat<f64> {
        let mut d = Mat::zeros(a.nrows(), a.ncols());
        for c in 0..a.ncols() {
            for (&r, &v) in a.row_idx_of_col_raw(c).iter().zip(a.val_of_col(c)) {
                d[(r, c)] += v;
            }
        }
        d
    }

    fn rhs(n: usize, c: usize, seed: f64) -> Mat<f64> {
        Mat::from_fn(n, c, |i, j| ((i * 7 + j * 13) as f64 * 0.37 + seed).sin())
    }

    fn max_abs_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
        let mut m: f64 = 0.0;
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                m = m.max((a[(i, j)] - b[(i, j)]).abs());
            }
        }
        m
    }

    /// Dense KKT oracle: [Q Cᵀ; C 0][x; λ] = [B; Y].
    fn kkt(q: &SparseMatrix, known: &[usize], b: &Mat<f64>, y: &Mat<f64>) -> Mat<f64> {
        let n = q.nrows();
        let k = known.len();
        let qd = dense(q);
        let m = Mat::from_fn(n + k, n + k, |i, j| {
            if i < n && j < n {
                qd[(i, j)]
            } else if i >= n && j < n {
                if known[i - n] == j {
                    1.0
                } else {
                    0.0
                }
            } else if i < n && j >= n {
                if known[j - n] == i {
                    1.0
                } else {
                    0.0
                }
            } else {
                0.0
            }
        });
        let r = Mat::from_fn(n + k, b.ncols(), |i, j| {
            if i < n {
                b[(i, j)]
            } else {
                y[(i - n, j)]
            }
        });
        let x = m.partial_piv_lu().solve(&r);
        x.subrows(0, n).to_owned()
    }

    #[test]
    fn elimination_equals_kkt_and_soft_limit() {
        let n = 60;
        let q = random_spd(n, 7);
        let known = vec![0, 5, 17, 40, 59];
        let b = rhs(n, 3, 0.3);
        let y = rhs(known.len(), 3, 1.1);
        let mut fq = FixedQuadratic::new(q.as_ref(), &known, &[]).unwrap();
        let x = fq
            .solve(b.as_ref(), y.as_ref(), Mat::zeros(0, 3).as_ref())
            .unwrap();
        let oracle = kkt(&q, &known, &b, &y);
        assert!(max_abs_diff(x.as_ref(), oracle.as_ref()) < 1e-10);

        // Soft weights 1e6 on the same entries approach the hard solution (~1/w).
        let w = 1e6;
        let soft: Vec<(usize, f64)> = known.iter().map(|&k| (k, w)).collect();
        let mut fs = FixedQuadratic::new(q.as_ref(), &[], &soft).unwrap();
        let xs = fs
            .solve(b.as_ref(), Mat::zeros(0, 3).as_ref(), y.as_ref())
            .unwrap();
        let e6 = max_abs_diff(xs.as_ref(), x.as_ref());
        fs.set_soft(&known.iter().map(|&k| (k, 1e3)).collect::<Vec<_>>())
            .unwrap();
        let xs3 = fs
            .solve(b.as_ref(), Mat::zeros(0, 3).as_ref(), y.as_ref())
            .unwrap();
        let e3 = max_abs_diff(xs3.as_ref(), x.as_ref());
        assert!(e6 < 1e-4, "soft 1e6 error {e6}");
        assert!(
            e6 < e3 / 100.0,
            "error must fall with the weight: {e3} -> {e6}"
        );
    }

    #[test]
    fn reuse_equals_fresh_factorization() {
        let n = 80;
        let q = random_spd(n, 3);
        let known = vec![2, 3, 50];
        let mut fq = FixedQuadratic::new(q.as_ref(), &known, &[]).unwrap();
        let none = Mat::zeros(0, 3);
        for seed in [0.5, 2.5] {
            let b = rhs(n, 3, seed);
            let y = rhs(known.len(), 3, seed * 3.0);
            let reused = fq.solve(b.as_ref(), y.as_ref(), none.as_ref()).unwrap();
            let mut fresh = FixedQuadratic::new(q.as_ref(), &known, &[]).unwrap();
            let x = fresh.solve(b.as_ref(), y.as_ref(), none.as_ref()).unwrap();
            assert!(max_abs_diff(reused.as_ref(), x.as_ref()) < 1e-12);
        }
    }

    #[test]
    fn soft_reweighting_keeps_symbolic_and_matches_fresh() {
        let n = 50;
        let q = random_spd(n, 11);
        let mut fq = FixedQuadratic::new(q.as_ref(), &[1], &[(10, 5.0)]).unwrap();
        let sym_before = Arc::as_ptr(&fq.symbolic().0);
        fq.set_soft(&[(20, 2.0), (30, 7.0)]).unwrap();
        assert_eq!(sym_before, Arc::as_ptr(&fq.symbolic().0));
        let b = rhs(n, 2, 0.1);
        let y = rhs(1, 2, 0.2);
        let t = rhs(2, 2, 0.9);
        let x = fq.solve(b.as_ref(), y.as_ref(), t.as_ref()).unwrap();
        let mut fresh = FixedQuadratic::new(q.as_ref(), &[1], &[(20, 2.0), (30, 7.0)]).unwrap();
        let xf = fresh.solve(b.as_ref(), y.as_ref(), t.as_ref()).unwrap();
        assert!(max_abs_diff(x.as_ref(), xf.as_ref()) < 1e-12);
    }

    #[test]
    fn a_sibling_shares_the_analysis_and_equals_a_fresh_system() {
        let n = 40;
        let q = random_spd(n, 9);
        let fq = FixedQuadratic::new(q.as_ref(), &[3, 17], &[(5, 2.0), (9, 4.0)]).unwrap();
        let soft = [(1, 7.0), (30, 0.5)];
        let mut twin = fq.sibling(&soft, usize::MAX).unwrap();
        assert!(Arc::ptr_eq(&twin.symbolic().0, &fq.symbolic().0));
        let mut fresh = FixedQuadratic::new(q.as_ref(), &[3, 17], &soft).unwrap();
        let (b, y, t) = (rhs(n, 1, 0.4), rhs(2, 1, 0.8), rhs(2, 1, 1.7));
        let x = twin.solve(b.as_ref(), y.as_ref(), t.as_ref()).unwrap();
        let xf = fresh.solve(b.as_ref(), y.as_ref(), t.as_ref()).unwrap();
        assert!(max_abs_diff(x.as_ref(), xf.as_ref()) < 1e-12);
        assert!(matches!(
            fq.sibling(&soft, fq.bytes() - 1),
            Err(SolverError::TooLarge { .. })
        ));
    }

    #[test]
    fn indefinite_is_reported_not_nan() {
        let t = [
            Triplet::new(0, 0, 1.0),
            Triplet::new(1, 1, -1.0),
            Triplet::new(0, 1, 0.0),
            Triplet::new(1, 0, 0.0),
        ];
        let q = sparse_from_triplets(2, 2, &t).unwrap();
        let e = FixedQuadratic::new(q.as_ref(), &[], &[]).unwrap_err();
        assert_eq!(e, SolverError::NotPositiveDefinite);
    }

    #[test]
    fn a_factor_over_the_limit_is_refused_before_allocation() {
        let q = random_spd(40, 5);
        let fq = FixedQuadratic::new(q.as_ref(), &[0], &[]).unwrap();
        let needed = fq.bytes();
        let e = FixedQuadratic::with_layout(q.as_ref(), &[0], &[], FactorLayout::Auto, needed - 1)
            .unwrap_err();
        assert_eq!(
            e,
            SolverError::TooLarge {
                needed,
                limit: needed - 1
            }
        );
        assert!(
            FixedQuadratic::with_layout(q.as_ref(), &[0], &[], FactorLayout::Auto, needed).is_ok()
        );
    }

    #[test]
    fn inconsistent_shapes_are_errors_not_panics() {
        let q = random_spd(10, 2);
        let shape =
            |r: Result<FixedQuadratic, SolverError>| matches!(r, Err(SolverError::Shape(_)));
        assert!(shape(FixedQuadratic::new(q.as_ref(), &[3, 1], &[])));
        assert!(shape(FixedQuadratic::new(q.as_ref(), &[1, 1], &[])));
        assert!(shape(FixedQuadratic::new(q.as_ref(), &[10], &[])));
        assert!(shape(FixedQuadratic::new(q.as_ref(), &[], &[(10, 1.0)])));
        let mut fq = FixedQuadratic::new(q.as_ref(), &[0, 4], &[(7, 2.0)]).unwrap();
        assert!(matches!(
            fq.set_soft(&[(11, 1.0)]),
            Err(SolverError::Shape(_))
        ));
        let (b, y, t) = (rhs(10, 3, 0.1), rhs(2, 3, 0.2), rhs(1, 3, 0.3));
        let x = fq.solve(b.as_ref(), y.as_ref(), t.as_ref()).unwrap();
        for (b, y, t) in [
            (rhs(9, 3, 0.1), y.clone(), t.clone()),
            (b.clone(), rhs(3, 3, 0.2), t.clone()),
            (b.clone(), y.clone(), rhs(0, 3, 0.3)),
            (b.clone(), rhs(2, 2, 0.2), t.clone()),
        ] {
            let mut out = Mat::from_fn(10, 3, |_, _| 7.0);
            let e = fq.solve_into(b.as_ref(), y.as_ref(), t.as_ref(), out.as_mut());
            assert!(matches!(e, Err(SolverError::Shape(_))), "{e:?}");
            assert!(
                out.col_iter().all(|c| c.iter().all(|&v| v == 7.0)),
                "out untouched"
            );
        }
        // A row-major output view receives the same solution.
        let mut rows = vec![[0.0f64; 3]; 10];
        fq.solve_into(
            b.as_ref(),
            y.as_ref(),
            t.as_ref(),
            MatMut::from_row_major_slice_mut(rows.as_flattened_mut(), 10, 3),
        )
        .unwrap();
        for (i, r) in rows.iter().enumerate() {
            for d in 0..3 {
                assert_eq!(r[d], x[(i, d)]);
            }
        }
    }

    #[test]
    fn all_known_needs_no_factorization() {
        let q = random_spd(5, 1);
        let known = vec![0, 1, 2, 3, 4];
        let mut fq = FixedQuadratic::new(q.as_ref(), &known, &[]).unwrap();
        let y = rhs(5, 3, 0.0);
        let x = fq
            .solve(
                rhs(5, 3, 1.0).as_ref(),
                y.as_ref(),
                Mat::zeros(0, 3).as_ref(),
            )
            .unwrap();
        assert_eq!(max_abs_diff(x.as_ref(), y.as_ref()), 0.0);
    }
}
