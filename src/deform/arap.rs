//! As-rigid-as-possible surface modeling (Sorkine & Alexa, SGP 2007;
//! docs/algorithms.md §4): the "spokes" energy with clamped cotangent weights,
//! solved by local/global iterations over a factorize-once global matrix.
//!
//! Energy (docs/algorithms.md §4.1):
//! `E(V', R) = Σ_i Σ_{j∈N(i)} w_ij ‖(p'_i − p'_j) − R_i (p_i − p_j)‖²`,
//! summed over *directed* edges (each undirected edge twice, once per end).
//!
//! Weights: `w_ij = ½ (cot α_ij + cot β_ij)` **clamped at 0** (or `w_ij = 1`
//! with `Weights::Uniform`, see [`Arap::with_weights`]), CGAL's
//! convention for `ORIGINAL_ARAP`: with non-negative weights both steps are
//! descent steps, so the energy never increases (§1.2, §4.4). A clamped
//! weight is raised to a floor of `1e-12 ×` the mean positive weight instead
//! of exactly 0, so a vertex whose every edge clamps still has a (negligible)
//! coupling and the global matrix stays positive definite on every held
//! component; this changes the energy by a relative ~1e-12.
//!
//! Stages, as CGAL's `Surface_mesh_deformation`: [`Arap::new`] precomputes
//! the weights and the global matrix, [`PreparedMethod::prepare`] factorizes
//! it for a constrained set, and [`PreparedMethod::solve`] takes the
//! iteration count and tolerance (CGAL's `deform(iterations, tolerance)`).
//!
//! Iteration semantics: each iteration runs the local step (best rotations
//! `R_i` for the *current* positions, [`rotation`](crate::mesh::rotation))
//! and then the global step (new positions for those rotations), libigl's
//! order (`arap_solve`). The
//! current positions start as the caller's `initial` (the previous solution,
//! or the rest mesh) **as given**: the first local step fits the rotations
//! to that shape and the first global step imposes the constraints. This is
//! CGAL's start (its `deform()` begins with a global step using the
//! rotations of the previous state, the identity at rest), so a first
//! iteration from rest is a Laplacian solve and a translation of all handles
//! is reproduced exactly in one iteration. Snapping the hard vertices onto
//! their targets before the first local step (libigl's convention for its
//! initial guess) is what a caller gets by passing such an `initial`.
//! Iteration stops after `iterations`, or when the relative energy change
//! `|E_k − E_{k−1}| / max(E_k, tiny)` falls below `tolerance` (the check is
//! skipped on the first iteration, as in CGAL's `deform()`), or when the
//! energy is negligible (below `1e-24 ×` the rest scale `Σ w_ij |e_ij|²`).
//! The energy `E_k` of iteration k (reported, and used by the stopping
//! test) is `min_R E(V'_k, R)`: the positions after the global step with the
//! rotations refitted to them, as CGAL computes it after its local step; the
//! local step that follows each global step provides it (one more local step
//! runs after the last iteration, so [`Arap::rotations`] always fits the
//! returned positions).
//!
//! Soft handles: the minimised objective is `E + Σ_s w_s ‖p'_s − t_s‖²`.
//!
//! Performance layout: one-rings and weights in CSR arrays aligned with each
//! other, rest edge vectors stored per directed edge, rayon over fixed vertex
//! chunks for the local step, the right-hand side and the energy (per-chunk
//! partial sums added in a fixed order, so results are deterministic), and
//! every buffer allocated in `new`/`prepare` (the energy history when a
//! solve starts) — the iteration loop allocates nothing. The right-hand
//! side and the positions are #V by 3 row arrays that the solver reads and
//! writes through strided views, without copies.

use faer::sparse::Triplet;
use faer::{MatMut, MatRef};
use nalgebra::Matrix3;
use rayon::prelude::*;

use crate::deform::footprint;
use crate::deform::operators::cotangent_weights;
use crate::deform::prepared::KeyedSystem;
use crate::deform::solver::{sparse_from_triplets, FactorLayout, SparseMatrix};
use crate::deform::{DeformError, Layout, PreparedMethod, Solution, SolverError, Weights};
use crate::mesh::rotation::{best_rotation, best_rotation_from, covariance};
use crate::mesh::{Topology, TriMesh};

/// Vertices per rayon task in the local step, the right-hand side and the energy.
const CHUNK: usize = 512;

/// Relative floor for clamped weights (see the module documentation).
const WEIGHT_FLOOR: f64 = 1e-12;

/// Most iterations whose energy is kept in the history.
const HISTORY_CAP: usize = 10_000;

/// Energies below this fraction of `Σ w_ij |e_ij|²` count as converged.
const ENERGY_NEGLIGIBLE: f64 = 1e-24;

/// ARAP deformation on a fixed rest mesh (spokes energy, clamped cot weights).
pub struct Arap {
    n: usize,
    /// #V by 3 rest positions.
    rest: Vec<[f64; 3]>,
    /// CSR offsets (#V + 1) into `nbr` / `edge`.
    offsets: Vec<usize>,
    /// Sorted one-ring of each vertex, concatenated.
    nbr: Vec<u32>,
    /// Per directed edge (i → j): rest edge `e_ij = p_i − p_j` and weight `w_ij`.
    edge: Vec<[f64; 4]>,
    /// Per vertex `c_i = Σ_j (w_ij / 2) e_ij` (the `R_i` half of the right-hand side).
    half_sum: Vec<[f64; 3]>,
    /// `K = −L_clamped`, #V by #V, symmetric positive semidefinite (an
    /// assembly failure, i.e. out of memory, is reported by `prepare`).
    k: Result<SparseMatrix, SolverError>,
    /// `Σ w_ij |e_ij|²`, the scale of the energy.
    energy_scale: f64,
    system: KeyedSystem,
    /// Soft set passed to the solver, (vertex, w/2) (see `prepare`).
    soft_half: Vec<(usize, f64)>,
    rotations: Vec<Matrix3<f64>>,
    /// Current positions, #V rows; the solver writes the global step's
    /// solution here.
    pos: Vec<[f64; 3]>,
    /// Right-hand side rows (#V), filled in parallel, read by the solver.
    rhs_rows: Vec<[f64; 3]>,
    /// Per-chunk energy partial sums.
    partial: Vec<f64>,
    /// Energy after each iteration of the last solve.
    history: Vec<f64>,
    /// Positions a solve with projection constraints started from (the
    /// depth gauge's targets); empty otherwise.
    reference: Vec<[f64; 3]>,
}

impl std::fmt::Debug for Arap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Arap")
            .field("n", &self.n)
            .field("directed_edges", &self.nbr.len())
            .field("prepared", &self.system.quadratic().is_some())
            .finish()
    }
}

/// Fused local step (docs/algorithms.md §4.2), in parallel over vertex chunks:
/// for every vertex `i`, the best rotation for `pos` (#V by 3),
/// warm-started from the rotation currently in `rot[i]` and written back,
/// then the vertex's energy term `Σ_j w_ij ‖e'_ij − R_i e_ij‖²` with that new
/// rotation, summed per chunk into `partial` (#V/CHUNK rounded up). The sum
/// of `partial` is thus `min_R E(pos, R)`.
/// The spokes `(e_ij, w_ij, e'_ij)` of vertex `i` for [`covariance`]: rest
/// edge and weight from `edge`, deformed edge from `pos` (#V by 3).
#[inline]
fn spokes<'a>(
    i: usize,
    offsets: &[usize],
    nbr: &'a [u32],
    edge: &'a [[f64; 4]],
    pos: &'a [[f64; 3]],
) -> impl Iterator<Item = ([f64; 3], f64, [f64; 3])> + 'a {
    let pi = pos[i];
    (offsets[i]..offsets[i + 1]).map(move |e| {
        let pj = pos[nbr[e] as usize];
        let [ex, ey, ez, w] = edge[e];
        (
            [ex, ey, ez],
            w,
            [pi[0] - pj[0], pi[1] - pj[1], pi[2] - pj[2]],
        )
    })
}

fn local_pass(
    offsets: &[usize],
    nbr: &[u32],
    edge: &[[f64; 4]],
    pos: &[[f64; 3]],
    rot: &mut [Matrix3<f64>],
    partial: &mut [f64],
) {
    rot.par_chunks_mut(CHUNK)
        .zip(partial.par_iter_mut())
        .enumerate()
        .for_each(|(c, (chunk, part))| {
            let mut acc = 0.0;
            for (k, r) in chunk.iter_mut().enumerate() {
                let i = c * CHUNK + k;
                let pi = pos[i];
                let sm = covariance(spokes(i, offsets, nbr, edge, pos));
                let ro = best_rotation_from(&sm, r);
                for e in offsets[i]..offsets[i + 1] {
                    let pj = pos[nbr[e] as usize];
                    let [ex, ey, ez, w] = edge[e];
                    let res = [
                        pi[0] - pj[0] - (ro[(0, 0)] * ex + ro[(0, 1)] * ey + ro[(0, 2)] * ez),
                        pi[1] - pj[1] - (ro[(1, 0)] * ex + ro[(1, 1)] * ey + ro[(1, 2)] * ez),
                        pi[2] - pj[2] - (ro[(2, 0)] * ex + ro[(2, 1)] * ey + ro[(2, 2)] * ez),
                    ];
                    acc += w * (res[0] * res[0] + res[1] * res[1] + res[2] * res[2]);
                }
                *r = ro;
            }
            *part = acc;
        });
}

/// Energy terms `Σ_j w_ij ‖e'_ij − R_i e_ij‖²` of `pos` (#V by 3) with `rot`
/// (#V), summed per vertex chunk into `partial` (#V/CHUNK rounded up).
fn energy_partials(
    offsets: &[usize],
    nbr: &[u32],
    edge: &[[f64; 4]],
    pos: &[[f64; 3]],
    rot: &[Matrix3<f64>],
    partial: &mut [f64],
) {
    let n = pos
        .len()
        .min(rot.len())
        .min(offsets.len().saturating_sub(1));
    partial.par_iter_mut().enumerate().for_each(|(c, out)| {
        let mut acc = 0.0;
        for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
            let r = &rot[i];
            let pi = pos[i];
            for e in offsets[i]..offsets[i + 1] {
                let pj = pos[nbr[e] as usize];
                let [ex, ey, ez, w] = edge[e];
                let re = [
                    r[(0, 0)] * ex + r[(0, 1)] * ey + r[(0, 2)] * ez,
                    r[(1, 0)] * ex + r[(1, 1)] * ey + r[(1, 2)] * ez,
                    r[(2, 0)] * ex + r[(2, 1)] * ey + r[(2, 2)] * ez,
                ];
                let d = [
                    pi[0] - pj[0] - re[0],
                    pi[1] - pj[1] - re[1],
                    pi[2] - pj[2] - re[2],
                ];
                acc += w * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            }
        }
        *out = acc;
    });
}

impl Arap {
    /// Precompute the clamped cot weights per directed edge (CSR aligned
    /// with the topology's sorted one-rings; [`cotangent_weights`] with
    /// clamping) and the global matrix `K = −L_clamped` on the rest mesh
    /// (#V by 3 positions). No factorization yet.
    pub fn new(mesh: &TriMesh, topology: &Topology) -> Self {
        Self::with_weights(mesh, topology, Weights::Cotangent)
    }

    /// As [`new`](Self::new), with `Weights::Uniform` giving every edge
    /// `w_ij = 1` (the umbrella-weighted ARAP energy: non-negative weights,
    /// so the descent guarantee holds; less faithful to the surface's metric
    /// on irregular meshes than the cotangent weights).
    pub fn with_weights(mesh: &TriMesh, topology: &Topology, weights: Weights) -> Self {
        let n = mesh.positions.len();
        let rest = mesh.positions.clone();
        let mut offsets = Vec::with_capacity(n + 1);
        offsets.push(0);
        let mut nbr = Vec::new();
        for v in 0..n {
            nbr.extend(topology.neighbors(v).iter().filter(|&&j| (j as usize) < n));
            offsets.push(nbr.len());
        }
        let slot = |i: usize, j: u32| -> Option<usize> {
            nbr[offsets[i]..offsets[i + 1]]
                .binary_search(&j)
                .ok()
                .map(|p| offsets[i] + p)
        };
        let weight = match weights {
            Weights::Uniform => vec![1.0f64; nbr.len()],
            Weights::Cotangent => {
                let mut weight = vec![0.0f64; nbr.len()];
                for (a, b, w) in cotangent_weights(mesh, true) {
                    if let (Some(x), Some(y)) = (slot(a as usize, b), slot(b as usize, a)) {
                        weight[x] = w;
                        weight[y] = w;
                    }
                }
                weight
            }
        };
        let (sum, count) = weight
            .iter()
            .filter(|&&w| w > 0.0)
            .fold((0.0, 0usize), |(s, c), &w| (s + w, c + 1));
        let floor = if count > 0 {
            WEIGHT_FLOOR * sum / count as f64
        } else {
            WEIGHT_FLOOR
        };
        let mut edge = Vec::with_capacity(nbr.len());
        let mut half_sum = vec![[0.0; 3]; n];
        let mut triplets = Vec::with_capacity(nbr.len() + n);
        let mut energy_scale = 0.0;
        for i in 0..n {
            let mut diag = 0.0;
            for e in offsets[i]..offsets[i + 1] {
                let j = nbr[e] as usize;
                let w = weight[e].max(floor);
                let d = [
                    rest[i][0] - rest[j][0],
                    rest[i][1] - rest[j][1],
                    rest[i][2] - rest[j][2],
                ];
                edge.push([d[0], d[1], d[2], w]);
                for a in 0..3 {
                    half_sum[i][a] += 0.5 * w * d[a];
                }
                energy_scale += w * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                diag += w;
                triplets.push(Triplet::new(i, j, -w));
            }
            triplets.push(Triplet::new(i, i, diag));
        }
        let k = sparse_from_triplets(n, n, &triplets);
        Arap {
            n,
            pos: rest.clone(),
            rest,
            offsets,
            nbr,
            edge,
            half_sum,
            k,
            energy_scale,
            // Solved at every iteration of every request: favour solve speed.
            system: KeyedSystem::new(FactorLayout::Simplicial),
            soft_half: Vec::new(),
            rotations: vec![Matrix3::identity(); n],
            rhs_rows: vec![[0.0; 3]; n],
            partial: vec![0.0; n.div_ceil(CHUNK)],
            history: Vec::new(),
            reference: Vec::new(),
        }
    }

    /// Number of vertices.
    pub fn n(&self) -> usize {
        self.n
    }

    /// The global matrix `K = −L_clamped` (#V by #V), if it could be assembled.
    pub fn matrix(&self) -> Option<&SparseMatrix> {
        self.k.as_ref().ok()
    }

    /// Sorted one-ring of vertex `i` and the clamped weights `w_ij` aligned with it.
    pub fn ring(&self, i: usize) -> (&[u32], impl Iterator<Item = f64> + '_) {
        let r = self.offsets[i]..self.offsets[i + 1];
        (&self.nbr[r.clone()], self.edge[r].iter().map(|e| e[3]))
    }

    /// Rotations of the last local step (#V); after a solve, the best
    /// rotations for the returned positions.
    pub fn rotations(&self) -> &[Matrix3<f64>] {
        &self.rotations
    }

    /// Current positions (#V by 3): the last global step's output.
    pub fn positions(&self) -> &[[f64; 3]] {
        &self.pos
    }

    /// ARAP energy `min_R E(V'_k, R)` after each iteration k of the last
    /// [`solve`](PreparedMethod::solve) (soft term included; the first
    /// 10,000 iterations).
    pub fn energy_history(&self) -> &[f64] {
        &self.history
    }

    /// Local step: best rotations (#V) for `positions` (#V by 3) into `out`,
    /// whose entries on input are the warm starts (e.g. the previous
    /// rotations; any rotation works, see [`best_rotation_from`]). Extra
    /// entries of either slice (length mismatch) are left alone.
    pub fn fit_rotations(&self, positions: &[[f64; 3]], out: &mut [Matrix3<f64>]) {
        let m = self.n.min(positions.len()).min(out.len());
        if m < self.n {
            // Fallback for inconsistent lengths: sequential, only vertices whose
            // rings are fully available.
            for (i, r) in out.iter_mut().enumerate().take(m) {
                let ok = self.nbr[self.offsets[i]..self.offsets[i + 1]]
                    .iter()
                    .all(|&j| (j as usize) < m);
                if ok {
                    *r = best_rotation(&covariance(spokes(
                        i,
                        &self.offsets,
                        &self.nbr,
                        &self.edge,
                        positions,
                    )));
                }
            }
            return;
        }
        let mut partial = vec![0.0; self.partial.len()];
        local_pass(
            &self.offsets,
            &self.nbr,
            &self.edge,
            positions,
            &mut out[..m],
            &mut partial,
        );
    }

    /// Local step on `positions` (#V by 3), storing the rotations in the
    /// object (see [`rotations`](Self::rotations)); the stored rotations are
    /// the warm starts.
    pub fn local_step(&mut self, positions: &[[f64; 3]]) {
        let mut rot = std::mem::take(&mut self.rotations);
        self.fit_rotations(positions, &mut rot);
        self.rotations = rot;
    }

    /// ARAP energy `Σ_i Σ_j w_ij ‖(p'_i − p'_j) − R_i e_ij‖²` of `positions`
    /// (#V by 3) for given `rotations` (#V). Returns +∞ on a length mismatch.
    pub fn energy_with(&self, positions: &[[f64; 3]], rotations: &[Matrix3<f64>]) -> f64 {
        if positions.len() != self.n || rotations.len() != self.n {
            return f64::INFINITY;
        }
        let mut partial = vec![0.0; self.partial.len()];
        energy_partials(
            &self.offsets,
            &self.nbr,
            &self.edge,
            positions,
            rotations,
            &mut partial,
        );
        partial.iter().sum()
    }

    /// ARAP energy of `positions` (#V by 3) with the best rotations for them
    /// (one local step, not stored). Returns +∞ on a length mismatch.
    pub fn energy(&self, positions: &[[f64; 3]]) -> f64 {
        if positions.len() != self.n {
            return f64::INFINITY;
        }
        let mut rot = vec![Matrix3::identity(); self.n];
        self.fit_rotations(positions, &mut rot);
        self.energy_with(positions, &rot)
    }

    /// Global step for the stored rotations: assemble
    /// `b_i = Σ_j (w_ij/2)(R_i + R_j) e_ij` (#V by 3, docs/algorithms.md §4.3)
    /// and solve `K x = b` with the layout's constraints; the result replaces
    /// the stored positions. [`SolverError::NotPrepared`] unless `layout` is
    /// the prepared one.
    pub fn global_step(&mut self, layout: &Layout) -> Result<&[[f64; 3]], DeformError> {
        let (offsets, nbr, edge, half, rot) = (
            &self.offsets,
            &self.nbr,
            &self.edge,
            &self.half_sum,
            &self.rotations,
        );
        self.rhs_rows
            .par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, rows)| {
                for (k, b) in rows.iter_mut().enumerate() {
                    let i = c * CHUNK + k;
                    let ri = &rot[i];
                    let h = half[i];
                    let mut acc = [0.0; 3];
                    for (a, x) in acc.iter_mut().enumerate() {
                        *x = ri[(a, 0)] * h[0] + ri[(a, 1)] * h[1] + ri[(a, 2)] * h[2];
                    }
                    for e in offsets[i]..offsets[i + 1] {
                        let rj = &rot[nbr[e] as usize];
                        let [ex, ey, ez, w] = edge[e];
                        let hw = 0.5 * w;
                        for (a, x) in acc.iter_mut().enumerate() {
                            *x += hw * (rj[(a, 0)] * ex + rj[(a, 1)] * ey + rj[(a, 2)] * ez);
                        }
                    }
                    *b = acc;
                }
            });
        let n = self.n;
        self.system.solve(
            layout,
            MatRef::from_row_major_slice(self.rhs_rows.as_flattened(), n, 3),
            layout.known_values().as_ref(),
            layout.soft_targets().as_ref(),
            &self.reference,
            MatMut::from_row_major_slice_mut(self.pos.as_flattened_mut(), n, 3),
        )?;
        Ok(&self.pos)
    }
}

impl PreparedMethod for Arap {
    fn vertex_count(&self) -> usize {
        self.n
    }

    fn state_bytes(&self) -> usize {
        footprint::total(&[
            &self.rest,
            &self.offsets,
            &self.nbr,
            &self.edge,
            &self.half_sum,
            &self.k,
            &self.soft_half,
            &self.rotations,
            &self.pos,
            &self.rhs_rows,
            &self.partial,
            &self.history,
            &self.reference,
        ])
    }

    fn system(&self) -> &KeyedSystem {
        &self.system
    }

    fn system_mut(&mut self) -> &mut KeyedSystem {
        &mut self.system
    }

    /// Factorize `K` restricted to the free vertices (hard handles and
    /// anchors eliminated, soft handles on the diagonal with weight `w/2`, so
    /// that the global step minimises `E + Σ_s w_s ‖p'_s − t_s‖²`: the ARAP
    /// energy is `4 (½ xᵀKx − xᵀb) + const` per coordinate).
    fn factorize(&mut self, layout: &Layout) -> Result<(), DeformError> {
        self.soft_half.clear();
        self.soft_half
            .extend(layout.soft().iter().map(|&(v, w)| (v, 0.5 * w)));
        let k = self.k.as_ref().map_err(Clone::clone)?;
        self.system
            .rebuild(layout, k, layout.known(), &self.soft_half, Some(0.5))?;
        Ok(())
    }

    /// At most `iterations` (at least 1) local/global iterations from
    /// `initial` (see the module documentation for the stopping rule).
    fn solve(
        &mut self,
        layout: &Layout,
        initial: &[[f64; 3]],
        iterations: usize,
        tolerance: f64,
    ) -> Result<Solution, DeformError> {
        if !self.system.fits(layout) {
            return Err(SolverError::NotPrepared.into());
        }
        let iterations = iterations.max(1);
        self.history.clear();
        self.history.reserve(iterations.min(HISTORY_CAP));
        // Start from `initial` as given (see the module documentation).
        if initial.len() == self.n && initial.iter().all(|p| p.iter().all(|x| x.is_finite())) {
            self.pos.copy_from_slice(initial);
        } else {
            self.pos.copy_from_slice(&self.rest);
        }
        // Projected vertices keep the depth they start the solve with (the gauge).
        if layout.projection().is_some() {
            self.reference.clone_from(&self.pos);
        }
        // Warm starts of the first local step: the identity, so that a solve
        // depends on its arguments only.
        self.rotations.fill(Matrix3::identity());
        let negligible = ENERGY_NEGLIGIBLE * self.energy_scale;
        // Iteration 1: local step on `initial`, global step.
        local_pass(
            &self.offsets,
            &self.nbr,
            &self.edge,
            &self.pos,
            &mut self.rotations,
            &mut self.partial,
        );
        self.global_step(layout)?;
        let mut prev = f64::INFINITY;
        let mut done = iterations;
        for it in 1..=iterations {
            // E_it = min_R E(x_it, R) = E(x_it, R_{it+1}), from the local step
            // that starts iteration it + 1 (also run after the last one, so
            // the stored rotations always fit the returned positions).
            local_pass(
                &self.offsets,
                &self.nbr,
                &self.edge,
                &self.pos,
                &mut self.rotations,
                &mut self.partial,
            );
            let e = self.partial.iter().sum::<f64>() + layout.soft_energy(&self.pos);
            if !e.is_finite() {
                return Err(DeformError::Solver(SolverError::NonFinite));
            }
            if self.history.len() < HISTORY_CAP {
                self.history.push(e);
            }
            let converged = e <= negligible
                || (it > 1 && (e - prev).abs() / e.max(f64::MIN_POSITIVE) < tolerance);
            if it == iterations || converged {
                done = it;
                break;
            }
            prev = e;
            self.global_step(layout)?;
        }
        let energy = self.history.last().copied().unwrap_or(f64::NAN);
        Ok(Solution::new(self.pos.clone(), energy, done))
    }
}
