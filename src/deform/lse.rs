//! Laplacian Surface Editing (Sorkine, Cohen-Or, Lipman, Alexa, Rössl,
//! Seidel; SGP 2004; docs/algorithms.md §3): Laplacian coordinates transformed by
//! per-vertex linearised similarities, a coupled 3n×3n least-squares system.
//!
//! Energy (§3.1): `E(V') = Σ_i ‖L(p'_i) − T_i(V') δ_i‖² + Σ_s w_s ‖p'_s − t_s‖²`
//! with `δ_i = L(p_i)` the rest Laplacian coordinates and
//! `T_i = s I + [h]ₓ` (plus a translation that does not act on δ) the
//! linearised similarity that best maps the rest ring `{i} ∪ N(i)` onto the
//! deformed one (§3.2–3.3). Its parameters are linear in `V'`:
//! `(s, h, t) = P_i b_i` with `P_i = A_i⁺` (7 by 3k, k = |ring|) the
//! pseudo-inverse of the 3k by 7 fit matrix of the **rest** ring, computed by
//! an SVD (nalgebra) of `A_i` in coordinates centred at `p_i` (the fitted
//! `s, h` do not depend on the origin; centring improves conditioning).
//! `T_i δ_i` is then a row of 3k coefficients per coordinate (§3.4).
//!
//! Unknowns and rows in block layout: unknown `d·n + v` is coordinate
//! d ∈ {x, y, z} of vertex v; row `d·n + i` is `(L x_d)_i − (T_i δ_i)_d`
//! (§3.5). `L` is the uniform Laplacian `I − D⁻¹A` (`1/d_i` weights, as in the
//! paper's implementations) or the cotangent one (`−L_cot`, unclamped). The
//! normal matrix `Q = MᵀM` (3n by 3n, symmetric, coupled across coordinates)
//! depends only on the rest mesh and is assembled once in [`Lse::new`].
//!
//! Constraints: hard handles and vertices held at rest are eliminated in 3n
//! space (all three coordinate unknowns of the vertex are known); a soft
//! handle puts its weight on the diagonal of its three coordinate unknowns.
//! [`FixedQuadratic`](crate::deform::solver::FixedQuadratic) minimises
//! `½ xᵀQx + ½ Σ w (x_s − t_s)²`, which is `½E`, so the soft weight
//! multiplies the squared distance in `E` directly (the same convention as
//! the naive Laplacian). The reported energy is `E` at the solution.
//!
//! Properties (§3.6): translations, uniform scalings and linearised
//! similarities of all handles are reproduced exactly; true rotations to
//! O(θ²). Caveat: `MᵀM` vanishes on the linearised similarities of the rest
//! mesh (7 dimensions per component), so the constraints must pin a
//! similarity on every moving component (for instance three non-collinear
//! constrained vertices); fewer make the system singular.

use faer::sparse::linalg::matmul::sparse_sparse_matmul;
use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use faer::{Mat, Par};
use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::deform::footprint;
use crate::deform::operators::{cotangent_laplacian, uniform_laplacian};
use crate::deform::prepared::{KeyedSystem, DEPTH_GAUGE};
use crate::deform::solver::SparseMatrix;
use crate::deform::{DeformError, Layout, PreparedMethod, Solution, SolverError, Weights};
use crate::mesh::{Topology, TriMesh};

/// Singular values of `A_i` below this fraction of the largest are dropped
/// from the pseudo-inverse.
const PINV_RTOL: f64 = 1e-12;

/// The LSE operator of a rest mesh: `M` (3n by 3n) and `Q = MᵀM`.
struct Operator {
    /// `Mᵀ` in column-compressed form, i.e. `M` row by row: column `r` of
    /// `mt` holds row `r` of `M`.
    mt: SparseMatrix,
    /// `Q = MᵀM`, 3n by 3n, full symmetric storage.
    q: SparseMatrix,
}

/// Laplacian surface editing on a fixed rest mesh.
pub struct Lse {
    n: usize,
    weights: Weights,
    op: Result<Operator, SolverError>,
    system: KeyedSystem,
    /// 3#K known unknowns and 3#S soft (unknown, weight) pairs of the prepared
    /// layout, then 2 per projected point (its in-view coordinates) and 1 per
    /// depth-gauged vertex.
    known3: Vec<usize>,
    soft3: Vec<(usize, f64)>,
    /// The prepared layout's view as (coordinate, sign) per camera axis.
    view_axes: Option<[(usize, f64); 3]>,
    /// Right-hand side (zero), known values, soft targets, solution: one column each.
    b: Mat<f64>,
    known_vals: Mat<f64>,
    soft_vals: Mat<f64>,
    sol: Mat<f64>,
}

impl std::fmt::Debug for Lse {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Lse")
            .field("n", &self.n)
            .field("weights", &self.weights)
            .field("prepared", &self.system.quadratic().is_some())
            .finish()
    }
}

/// Rows `(T_i δ_i)_d` for d ∈ {x, y, z} as coefficients on
/// `b_i = (x'_ring; y'_ring; z'_ring)`: 3 by 3k, row-major (docs/algorithms.md
/// §3.3–3.4). `ring` (k vertices, `i` included) and `rest` give the rest
/// positions, `centre` the origin of the fit, `delta` = δ_i.
fn similarity_rows(ring: &[u32], rest: &[[f64; 3]], centre: [f64; 3], delta: [f64; 3]) -> Vec<f64> {
    let k = ring.len();
    let mut a = DMatrix::<f64>::zeros(3 * k, 7);
    for (r, &j) in ring.iter().enumerate() {
        let p = rest[j as usize];
        let (x, y, z) = (p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]);
        // x-row: s x − h3 y + h2 z + tx
        a[(r, 0)] = x;
        a[(r, 2)] = z;
        a[(r, 3)] = -y;
        a[(r, 4)] = 1.0;
        // y-row: h3 x + s y − h1 z + ty
        a[(k + r, 0)] = y;
        a[(k + r, 1)] = -z;
        a[(k + r, 3)] = x;
        a[(k + r, 5)] = 1.0;
        // z-row: −h2 x + h1 y + s z + tz
        a[(2 * k + r, 0)] = z;
        a[(2 * k + r, 1)] = y;
        a[(2 * k + r, 2)] = -x;
        a[(2 * k + r, 6)] = 1.0;
    }
    let mut out = vec![0.0; 9 * k];
    let svd = a.svd(true, true);
    let smax = svd.singular_values.max();
    if !(smax.is_finite() && smax > 0.0) {
        return out;
    }
    let Ok(p) = svd.pseudo_inverse(PINV_RTOL * smax) else {
        return out;
    };
    let [dx, dy, dz] = delta;
    let c = 3 * k;
    for col in 0..c {
        let (s, h1, h2, h3) = (p[(0, col)], p[(1, col)], p[(2, col)], p[(3, col)]);
        out[col] = dx * s - dy * h3 + dz * h2;
        out[c + col] = dx * h3 + dy * s - dz * h1;
        out[2 * c + col] = -dx * h2 + dy * h1 + dz * s;
    }
    if out.iter().all(|x| x.is_finite()) {
        out
    } else {
        vec![0.0; 9 * k]
    }
}

/// Assemble `M` row by row (as the columns of `Mᵀ`) and `Q = MᵀM`.
fn build_operator(
    mesh: &TriMesh,
    topology: &Topology,
    weights: Weights,
) -> Result<Operator, SolverError> {
    let n = mesh.positions.len();
    let rest = &mesh.positions;
    // Rings {i} ∪ N(i), sorted, as CSR.
    let mut ring_off = Vec::with_capacity(n + 1);
    ring_off.push(0usize);
    let mut ring: Vec<u32> = Vec::new();
    for i in 0..n {
        let nb = topology.neighbors(i);
        let mut placed = false;
        for &j in nb.iter().filter(|&&j| (j as usize) < n) {
            if !placed && j as usize > i {
                ring.push(i as u32);
                placed = true;
            }
            ring.push(j);
        }
        if !placed {
            ring.push(i as u32);
        }
        ring_off.push(ring.len());
    }
    // Laplacian rows aligned with the rings (L's pattern is within them).
    let l = match weights {
        Weights::Uniform => uniform_laplacian(mesh),
        Weights::Cotangent => cotangent_laplacian(mesh, false),
    };
    let sign = match weights {
        Weights::Uniform => 1.0,
        // −L_cot: positive diagonal like the uniform operator (the sign does
        // not change the energy).
        Weights::Cotangent => -1.0,
    };
    let mut lval = vec![0.0f64; ring.len()];
    for c in 0..l.ncols().min(n) {
        for (&r, &v) in l.row_idx_of_col_raw(c).iter().zip(l.val_of_col(c)) {
            if r < n {
                if let Ok(p) = ring[ring_off[r]..ring_off[r + 1]].binary_search(&(c as u32)) {
                    lval[ring_off[r] + p] += sign * v;
                }
            }
        }
    }
    // Per-vertex fits, in parallel.
    let coef: Vec<Vec<f64>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let rg = &ring[ring_off[i]..ring_off[i + 1]];
            let lv = &lval[ring_off[i]..ring_off[i + 1]];
            let mut delta = [0.0; 3];
            for (&j, &w) in rg.iter().zip(lv) {
                for (d, x) in delta.iter_mut().enumerate() {
                    *x += w * rest[j as usize][d];
                }
            }
            if rg.len() < 2 {
                return vec![0.0; 9 * rg.len()];
            }
            similarity_rows(rg, rest, rest[i], delta)
        })
        .collect();
    // Rows of M: row d·n + i has 3k entries, columns blk·n + ring[r], sorted.
    let n3 = 3 * n;
    let mut col_ptr = Vec::with_capacity(n3 + 1);
    col_ptr.push(0usize);
    let nnz: usize = (0..n).map(|i| 9 * (ring_off[i + 1] - ring_off[i])).sum();
    let mut row_idx = Vec::with_capacity(nnz);
    let mut val = Vec::with_capacity(nnz);
    for d in 0..3 {
        for i in 0..n {
            let rg = &ring[ring_off[i]..ring_off[i + 1]];
            let lv = &lval[ring_off[i]..ring_off[i + 1]];
            let k = rg.len();
            let row = &coef[i][d * 3 * k..(d + 1) * 3 * k];
            for blk in 0..3 {
                for (r, &j) in rg.iter().enumerate() {
                    let mut v = -row[blk * k + r];
                    if blk == d {
                        v += lv[r];
                    }
                    row_idx.push(blk * n + j as usize);
                    val.push(v);
                }
            }
            col_ptr.push(row_idx.len());
        }
    }
    let sym = SymbolicSparseColMat::new_checked(n3, n3, col_ptr, None, row_idx);
    let mt = SparseColMat::new(sym, val);
    let m = mt
        .as_ref()
        .transpose()
        .to_col_major()
        .map_err(|e| SolverError::Construction(format!("{e:?}")))?;
    let q = sparse_sparse_matmul(mt.as_ref(), m.as_ref(), 1.0, Par::Seq)
        .map_err(|e| SolverError::Construction(format!("{e:?}")))?;
    Ok(Operator { mt, q })
}

impl Lse {
    /// Precompute the per-vertex similarity fits, `M` and `Q = MᵀM` on the
    /// rest mesh (no factorization yet).
    pub fn new(mesh: &TriMesh, topology: &Topology, weights: Weights) -> Self {
        let n = mesh.positions.len();
        Lse {
            n,
            weights,
            op: build_operator(mesh, topology, weights),
            system: KeyedSystem::default(),
            known3: Vec::new(),
            soft3: Vec::new(),
            view_axes: None,
            b: Mat::zeros(3 * n, 1),
            known_vals: Mat::zeros(0, 1),
            soft_vals: Mat::zeros(0, 1),
            sol: Mat::zeros(3 * n, 1),
        }
    }

    /// The normal matrix `MᵀM` (3#V by 3#V, block layout), if it could be assembled.
    pub fn normal_matrix(&self) -> Option<&SparseMatrix> {
        self.op.as_ref().ok().map(|o| &o.q)
    }

    /// `E_L(V') = ‖M x‖²` of #V by 3 `positions` (without the soft term):
    /// the Laplacian-coordinate residual. +∞ on a length mismatch.
    pub fn distortion(&self, positions: &[[f64; 3]]) -> f64 {
        let Ok(op) = &self.op else {
            return f64::INFINITY;
        };
        if positions.len() != self.n {
            return f64::INFINITY;
        }
        let n = self.n;
        let mt = op.mt.as_ref();
        (0..3 * n)
            .map(|r| {
                let y: f64 = mt
                    .row_idx_of_col_raw(r)
                    .iter()
                    .zip(mt.val_of_col(r))
                    .map(|(&c, &v)| v * positions[c % n][c / n])
                    .sum();
                y * y
            })
            .sum()
    }
}

impl PreparedMethod for Lse {
    fn vertex_count(&self) -> usize {
        self.n
    }

    fn state_bytes(&self) -> usize {
        let op = self
            .op
            .as_ref()
            .map_or(0, |o| footprint::total(&[&o.mt, &o.q]));
        op + footprint::total(&[
            &self.known3,
            &self.soft3,
            &self.b,
            &self.known_vals,
            &self.soft_vals,
            &self.sol,
        ])
    }

    fn system(&self) -> &KeyedSystem {
        &self.system
    }

    fn system_mut(&mut self) -> &mut KeyedSystem {
        &mut self.system
    }

    fn factorize(&mut self, layout: &Layout) -> Result<(), DeformError> {
        let op = self.op.as_ref().map_err(Clone::clone)?;
        // Projection constraints (docs/algorithms.md §8): the coupled 3n
        // system has no per-coordinate frame to rotate into, so a view along
        // coordinate axes (the plane views) is needed; its in-view
        // coordinates are then single unknowns with the point's weight, and
        // its depth gets the gauge. Another view is refused before anything
        // changes, so the system prepared before stays usable.
        let view_axes = layout
            .projection()
            .map(|pl| {
                signed_axes(pl.axes()).ok_or_else(|| {
                    SolverError::Unsupported(
                        "lse fits sketches drawn in a plane view (xz, xy or yz) only".into(),
                    )
                })
            })
            .transpose()?;
        let n = self.n;
        self.soft3.clear();
        for d in 0..3 {
            self.soft3
                .extend(layout.soft().iter().map(|&(v, w)| (d * n + v, w)));
        }
        self.known3.clear();
        for d in 0..3 {
            self.known3
                .extend(layout.known().iter().map(|&v| d * n + v));
        }
        if let (Some(pl), Some(axes)) = (layout.projection(), view_axes) {
            let gauge = DEPTH_GAUGE * mean_diagonal(&op.q);
            for &(v, w) in pl.points() {
                self.soft3.push((axes[0].0 * n + v, w));
                self.soft3.push((axes[1].0 * n + v, w));
            }
            for &v in pl.gauge() {
                self.soft3.push((axes[2].0 * n + v, gauge));
            }
        }
        self.view_axes = view_axes;
        self.system
            .rebuild(layout, &op.q, &self.known3, &self.soft3, None)?;
        Ok(())
    }

    /// One linear solve; `initial`, `iterations` and `tolerance` are not used
    /// (the energy is quadratic).
    fn solve(
        &mut self,
        layout: &Layout,
        initial: &[[f64; 3]],
        _iterations: usize,
        _tolerance: f64,
    ) -> Result<Solution, DeformError> {
        let system = self.system.prepared_for(layout)?;
        let n = self.n;
        let (known_values, soft_targets) = (layout.known_values(), layout.soft_targets());
        let nk = known_values.nrows();
        let ns = soft_targets.nrows();
        if self.known_vals.nrows() != 3 * nk {
            self.known_vals = Mat::zeros(3 * nk, 1);
        }
        if self.soft_vals.nrows() != self.soft3.len() {
            self.soft_vals = Mat::zeros(self.soft3.len(), 1);
        }
        for d in 0..3 {
            for p in 0..nk {
                self.known_vals[(d * nk + p, 0)] = known_values[(p, d)];
            }
            for s in 0..ns {
                self.soft_vals[(d * ns + s, 0)] = soft_targets[(s, d)];
            }
        }
        if let (Some(pl), Some(axes)) = (layout.projection(), self.view_axes) {
            // Camera coordinate e is sign · p[coordinate].
            for k in 0..pl.points().len() {
                for (e, &(_, sign)) in axes.iter().take(2).enumerate() {
                    self.soft_vals[(3 * ns + 2 * k + e, 0)] = sign * pl.camera_target(k, e);
                }
            }
            let row = 3 * ns + 2 * pl.points().len();
            for (g, &v) in pl.gauge().iter().enumerate() {
                self.soft_vals[(row + g, 0)] = initial.get(v).map_or(0.0, |p| p[axes[2].0]);
            }
        }
        system.solve_into(
            self.b.as_ref(),
            self.known_vals.as_ref(),
            self.soft_vals.as_ref(),
            self.sol.as_mut(),
        )?;
        let positions: Vec<[f64; 3]> = (0..n)
            .map(|v| [0, 1, 2].map(|d| self.sol[(d * n + v, 0)]))
            .collect();
        let distortion = self.distortion(&positions);
        Ok(Solution::linear(layout, positions, distortion))
    }
}

/// The view rotation as (coordinate, sign) per camera axis when each of its
/// rows is ± a coordinate axis.
fn signed_axes(r: &nalgebra::Matrix3<f64>) -> Option<[(usize, f64); 3]> {
    let mut out = [(0, 1.0); 3];
    for (e, o) in out.iter_mut().enumerate() {
        let d = (0..3).find(|&d| (r[(e, d)].abs() - 1.0).abs() < 1e-12)?;
        *o = (d, r[(e, d)].signum());
    }
    Some(out)
}

/// Mean absolute diagonal of a square sparse matrix (1 when empty).
fn mean_diagonal(q: &SparseMatrix) -> f64 {
    let n = q.ncols();
    if n == 0 {
        return 1.0;
    }
    let sum: f64 = (0..n)
        .map(|c| {
            q.row_idx_of_col_raw(c)
                .iter()
                .zip(q.val_of_col(c))
                .find(|(&r, _)| r == c)
                .map_or(0.0, |(_, &v)| v.abs())
        })
        .sum();
    sum / n as f64
}
