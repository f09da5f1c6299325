//! Per-face target rotations propagated from groups of vertices with known
//! rotations (docs/algorithms.md §5.4.4–5; the sketch-fitting thesis eq. 4.7;
//! Popa, Julius & Sheffer 2006; Zayer, Rössl, Karni & Seidel 2005 for the
//! harmonic spreading): the targets `T_f` of the
//! [`gradient`](crate::deform::gradient) method.
//!
//! For groups a = 1..k of vertices with rotations `R_a`:
//! 1. harmonic weights: `L ω^a = 0` on the free vertices with `ω^a = 1` on
//!    group a and 0 on the other groups (one factorization of the cotangent
//!    Laplacian with every group vertex eliminated, k right-hand sides). On
//!    every vertex of a piece that holds a group vertex the weights sum to 1;
//!    pieces without one get ω = 0 (identity targets). The cotangent weights
//!    are not clamped, so on meshes with obtuse angles a weight may leave
//!    [0, 1] slightly; the sum stays 1.
//! 2. face weights: the mean of the three corner weights;
//! 3. blend in rotation-vector space (Alexa 2002's `⊕`, `⊙` for rotations):
//!    `T_f = exp(Σ_a ω_f^a log R_a)`.
//!
//! Anchors that must stay put enter as groups with `R = I`. The weights
//! depend only on the vertex sets: [`RotationField`] keeps them (and the
//! factorization) while the sets stay the same, so new rotations for the same
//! sets — the interactive case — cost one blend per face.
//!
//! Rotation logs use the principal angle in [0, π]; a rotation by exactly π
//! has two opposite logs and the blend then takes one of them, so keep the
//! group rotations below π for a well-defined field.

use faer::Mat;
use nalgebra::{Matrix3, Rotation3, Vector3};
use thiserror::Error;

use crate::deform::gradient::poisson_matrix;
use crate::deform::operators::{face_areas, gradient_operator};
use crate::deform::solver::{FixedQuadratic, SolverError, SparseMatrix};
use crate::mesh::TriMesh;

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

/// Largest `|RᵀR − I|` entry accepted for a group rotation.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// Why a rotation field could not be built.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RotationFieldError {
    #[error("group {group} has no vertex")]
    EmptyGroup { group: usize },
    #[error("group {group}: vertex index {index} is out of range (the mesh has {count} vertices)")]
    IndexOutOfRange {
        group: usize,
        index: u32,
        count: usize,
    },
    #[error("vertex {vertex} is in groups {first} and {second}")]
    Overlap {
        vertex: u32,
        first: usize,
        second: usize,
    },
    #[error("the matrix of group {group} is not a rotation (orthonormal, det +1)")]
    NotARotation { group: usize },
    #[error(transparent)]
    Solver(#[from] SolverError),
}

/// `log R`: the rotation vector `θ k` (axis k, angle θ ∈ [0, π]) of a
/// rotation matrix. Accurate near 0 (`atan2` of the antisymmetric and
/// symmetric parts) and near π (axis from the symmetric part `(R + Rᵀ)/2 −
/// cos θ I = (1 − cos θ) k kᵀ`).
pub fn rotation_log(r: &Matrix3<f64>) -> Vector3<f64> {
    // sin θ · k from the antisymmetric part, cos θ from the trace.
    let a = 0.5
        * Vector3::new(
            r[(2, 1)] - r[(1, 2)],
            r[(0, 2)] - r[(2, 0)],
            r[(1, 0)] - r[(0, 1)],
        );
    let c = (0.5 * (r.trace() - 1.0)).clamp(-1.0, 1.0);
    let s = a.norm();
    let theta = s.atan2(c);
    if c >= 0.0 {
        return if s > 0.0 { a * (theta / s) } else { a };
    }
    // θ > π/2: 1 − cos θ ≥ 1, the symmetric part is well conditioned.
    let b = 0.5 * (r + r.transpose()) - Matrix3::identity() * c;
    let j = (0..3)
        .max_by(|&i, &k| b[(i, i)].total_cmp(&b[(k, k)]))
        .unwrap_or(0);
    let col = b.column(j).into_owned();
    let mut k = col / (b[(j, j)].max(0.0) * (1.0 - c)).sqrt();
    if k.dot(&a) < 0.0 {
        k = -k;
    }
    match k.try_normalize(0.0) {
        Some(k) => k * theta,
        None => Vector3::zeros(),
    }
}

/// `exp [v]ₓ`: the rotation by `|v|` about `v` (Rodrigues).
pub fn rotation_exp(v: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::new(*v).into_inner()
}

/// `exp(Σ ω_a log R_a)` for (weight, rotation) terms: Alexa's linear
/// combination of transformations restricted to rotations (thesis eq. 4.7,
/// docs/algorithms.md §5.4.4). One term with ω = ½ gives the rotation by half
/// the angle about the same axis.
pub fn blend_rotations(terms: &[(f64, Matrix3<f64>)]) -> Matrix3<f64> {
    let v = terms
        .iter()
        .fold(Vector3::zeros(), |acc, (w, r)| acc + *w * rotation_log(r));
    rotation_exp(&v)
}

/// Whether `r` is a rotation within [`ROTATION_TOLERANCE`].
pub fn is_rotation(r: &Matrix3<f64>) -> bool {
    r.iter().all(|x| x.is_finite())
        && (r.transpose() * r - Matrix3::identity()).amax() <= ROTATION_TOLERANCE
        && r.determinant() > 0.0
}

/// The rotation nearest to `m` in the Frobenius norm (the orthogonal factor
/// of the polar decomposition, a reflection corrected to a rotation):
/// `U diag(1, 1, det(UVᵀ)) Vᵀ` from the SVD `m = U Σ Vᵀ`. `None` when `m` is
/// not finite or has rank below 2 (no unique answer).
pub fn nearest_rotation(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    if m.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut sv: Vec<(usize, f64)> = svd.singular_values.iter().copied().enumerate().collect();
    sv.sort_by(|a, b| b.1.total_cmp(&a.1));
    if !(sv[0].1 > 0.0 && sv[1].1 > 1e-12 * sv[0].1) {
        return None;
    }
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        // Flip the direction of the smallest singular value.
        d[(sv[2].0, sv[2].0)] = -1.0;
    }
    Some(u * d * vt)
}

/// The rotation part of a column-major 4×4 handle transform (a handle's
/// `transform` target): [`nearest_rotation`] of its upper-left 3×3 block, so a
/// similarity `s R` gives `R`. `None` as for [`nearest_rotation`].
pub fn transform_rotation(column_major: &[f64; 16]) -> Option<Matrix3<f64>> {
    nearest_rotation(&Matrix3::from_fn(|r, c| column_major[4 * c + r]))
}

/// Harmonic weights of k vertex groups.
#[derive(Debug, Clone, PartialEq)]
pub struct HarmonicWeights {
    /// #V by k: `ω^a` per vertex.
    pub vertex: Mat<f64>,
    /// #F by k: the mean of each face's corner weights.
    pub face: Mat<f64>,
}

/// The harmonic rotation field of a mesh: its Laplacian, and the weights of
/// the last group sets with their factorization.
pub struct RotationField {
    triangles: Vec<[u32; 3]>,
    /// #V by #V `−L_cot = GᵀAG`.
    k: SparseMatrix,
    pieces: Pieces,
    factor: Option<FixedQuadratic>,
    /// The normalised (sorted) sets the cached weights answer for.
    cache: Option<(Vec<Vec<u32>>, HarmonicWeights)>,
    factorizations: usize,
    solves: usize,
}

impl std::fmt::Debug for RotationField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RotationField")
            .field("n", &self.k.nrows())
            .field("faces", &self.triangles.len())
            .field("factorizations", &self.factorizations)
            .finish()
    }
}

impl RotationField {
    /// Heap bytes of the field: its Laplacian, piece labels, factorization
    /// and cached weights.
    pub fn heap_bytes(&self) -> usize {
        use super::footprint::Footprint;
        let cache = self.cache.as_ref().map_or(0, |(sets, w)| {
            sets.iter().map(Footprint::heap_bytes).sum::<usize>()
                + w.vertex.heap_bytes()
                + w.face.heap_bytes()
        });
        self.triangles.heap_bytes()
            + self.k.heap_bytes()
            + self.pieces.of.heap_bytes()
            + self.factor.as_ref().map_or(0, FixedQuadratic::bytes)
            + cache
    }

    /// Precompute the cotangent Laplacian of the rest mesh (no factorization yet).
    pub fn new(mesh: &TriMesh) -> Self {
        let g = gradient_operator(mesh);
        let k = poisson_matrix(&g, &face_areas(mesh));
        Self::with_operators(mesh, &g, k)
    }

    /// As [`new`](Self::new), given the mesh's gradient operator `g` (3·#F by
    /// #V) and `k = GᵀΨG` with ψ = face area (the cotangent Laplacian `−L`),
    /// when the caller has them already.
    pub fn with_operators(mesh: &TriMesh, g: &SparseMatrix, k: SparseMatrix) -> Self {
        RotationField {
            triangles: mesh.triangles.clone(),
            k,
            pieces: Pieces::new(mesh, g),
            factor: None,
            cache: None,
            factorizations: 0,
            solves: 0,
        }
    }

    /// Factorizations of the harmonic system so far.
    pub fn factorizations(&self) -> usize {
        self.factorizations
    }

    /// Harmonic solves so far (k right-hand sides each).
    pub fn solves(&self) -> usize {
        self.solves
    }

    /// Check the groups and return them sorted and deduplicated.
    fn normalise(&self, sets: &[&[u32]]) -> Result<Vec<Vec<u32>>, RotationFieldError> {
        let n = self.k.nrows();
        let mut owner = vec![usize::MAX; n];
        let mut out = Vec::with_capacity(sets.len());
        for (group, set) in sets.iter().enumerate() {
            if set.is_empty() {
                return Err(RotationFieldError::EmptyGroup { group });
            }
            let mut s = set.to_vec();
            s.sort_unstable();
            s.dedup();
            for &v in &s {
                let o = owner
                    .get_mut(v as usize)
                    .ok_or(RotationFieldError::IndexOutOfRange {
                        group,
                        index: v,
                        count: n,
                    })?;
                if *o != usize::MAX {
                    return Err(RotationFieldError::Overlap {
                        vertex: v,
                        first: *o,
                        second: group,
                    });
                }
                *o = group;
            }
            out.push(s);
        }
        Ok(out)
    }

    /// Harmonic weights of vertex groups (#V by k and #F by k), solved only
    /// when the sets differ from the last call's.
    pub fn weights(&mut self, sets: &[&[u32]]) -> Result<&HarmonicWeights, RotationFieldError> {
        let sets = self.normalise(sets)?;
        let fresh = !matches!(&self.cache, Some((s, _)) if *s == sets);
        if fresh {
            self.cache = None;
            let w = self.solve_weights(&sets)?;
            self.cache = Some((sets, w));
        }
        Ok(&self.cache.as_ref().expect("filled above").1)
    }

    fn solve_weights(&mut self, sets: &[Vec<u32>]) -> Result<HarmonicWeights, RotationFieldError> {
        let n = self.k.nrows();
        let k = sets.len();
        let mut owner = vec![usize::MAX; n];
        let mut reached = vec![false; self.pieces.count()];
        for (a, s) in sets.iter().enumerate() {
            for &v in s {
                owner[v as usize] = a;
                if let Some(p) = self.pieces.of(v as usize) {
                    reached[p] = true;
                }
            }
        }
        // Eliminated: group vertices (their own weight), vertices without
        // energy and pieces no group reaches (weight 0 for every group).
        let known: Vec<usize> = (0..n)
            .filter(|&v| owner[v] != usize::MAX || self.pieces.of(v).is_none_or(|p| !reached[p]))
            .collect();
        let mut vertex = Mat::zeros(n, k);
        if k > 0 {
            if self.factor.as_ref().is_none_or(|f| f.known() != known) {
                self.factor = None;
                self.factor = Some(FixedQuadratic::new(self.k.as_ref(), &known, &[])?);
                self.factorizations += 1;
            }
            let values = Mat::from_fn(
                known.len(),
                k,
                |i, a| {
                    if owner[known[i]] == a {
                        1.0
                    } else {
                        0.0
                    }
                },
            );
            let factor = self.factor.as_mut().expect("factorized above");
            factor.solve_into(
                Mat::zeros(n, k).as_ref(),
                values.as_ref(),
                Mat::zeros(0, k).as_ref(),
                vertex.as_mut(),
            )?;
            self.solves += 1;
        }
        let face = Mat::from_fn(self.triangles.len(), k, |f, a| {
            let t = self.triangles[f];
            t.iter()
                .map(|&v| {
                    let v = v as usize;
                    if v < n {
                        vertex[(v, a)]
                    } else {
                        0.0
                    }
                })
                .sum::<f64>()
                / 3.0
        });
        Ok(HarmonicWeights { vertex, face })
    }

    /// The #F targets `T_f = exp(Σ_a ω_f^a log R_a)` of (vertex set, rotation)
    /// groups: what a session hands to
    /// [`Gradient::set_face_targets`](crate::deform::gradient::Gradient::set_face_targets).
    /// For handle updates: each `transform` handle's vertices with its
    /// [`transform_rotation`], other handles and the anchors with `I`. When
    /// every rotation is the identity no system is solved.
    pub fn face_targets(
        &mut self,
        groups: &[(Vec<u32>, Matrix3<f64>)],
    ) -> Result<Vec<Matrix3<f64>>, RotationFieldError> {
        if let Some(group) = groups.iter().position(|(_, r)| !is_rotation(r)) {
            return Err(RotationFieldError::NotARotation { group });
        }
        let logs: Vec<Vector3<f64>> = groups.iter().map(|(_, r)| rotation_log(r)).collect();
        let sets: Vec<&[u32]> = groups.iter().map(|(s, _)| s.as_slice()).collect();
        let m = self.triangles.len();
        if logs.iter().all(|l| *l == Vector3::zeros()) {
            self.normalise(&sets)?;
            return Ok(vec![Matrix3::identity(); m]);
        }
        let w = self.weights(&sets)?;
        Ok((0..m)
            .map(|f| {
                let v = logs
                    .iter()
                    .enumerate()
                    .fold(Vector3::zeros(), |acc, (a, l)| acc + w.face[(f, a)] * l);
                rotation_exp(&v)
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rot(axis: [f64; 3], angle: f64) -> Matrix3<f64> {
        Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(Vector3::from(axis)), angle)
            .into_inner()
    }

    #[test]
    fn log_inverts_exp_from_tiny_angles_to_pi() {
        for &(axis, angle) in &[
            ([1.0, 2.0, 3.0], 1e-9),
            ([0.3, -1.0, 0.2], 0.7),
            ([-2.0, 0.5, 1.0], 2.5),
            ([0.0, 0.0, 1.0], std::f64::consts::PI - 1e-7),
            ([1.0, 1.0, 0.0], std::f64::consts::PI),
        ] {
            let r = rot(axis, angle);
            let l = rotation_log(&r);
            assert!(
                (l.norm() - angle).abs() < 1e-12,
                "angle {angle}: {}",
                l.norm()
            );
            assert!((rotation_exp(&l) - r).amax() < 1e-14, "angle {angle}");
            let k = Vector3::from(axis).normalize();
            if angle < 3.0 {
                assert!((l / angle - k).amax() < 1e-9, "axis at {angle}");
            } else {
                assert!((l.normalize().dot(&k).abs() - 1.0).abs() < 1e-12);
            }
        }
        assert_eq!(rotation_log(&Matrix3::identity()), Vector3::zeros());
    }

    #[test]
    fn nearest_rotation_of_similarities_and_reflections() {
        let r = rot([0.2, 1.0, -0.4], 1.3);
        let got = nearest_rotation(&(2.5 * r)).unwrap();
        assert!((got - r).amax() < 1e-13);
        // A reflection: the nearest rotation flips the least-stretched axis.
        let m = Matrix3::from_diagonal(&Vector3::new(3.0, 2.0, -1.0));
        let got = nearest_rotation(&m).unwrap();
        assert!((got - Matrix3::identity()).amax() < 1e-13);
        assert!(nearest_rotation(&Matrix3::zeros()).is_none());
        let rank1 = Vector3::new(1.0, 2.0, 3.0) * Vector3::new(0.0, 1.0, 1.0).transpose();
        assert!(nearest_rotation(&rank1).is_none());
        let mut nan = r;
        nan[(1, 2)] = f64::NAN;
        assert!(nearest_rotation(&nan).is_none());
        // Column-major 4×4 with a translation column: the block is read transposed correctly.
        let mut cm = [0.0; 16];
        for c in 0..3 {
            for rr in 0..3 {
                cm[4 * c + rr] = 0.5 * r[(rr, c)];
            }
        }
        cm[12] = 4.0;
        cm[15] = 1.0;
        assert!((transform_rotation(&cm).unwrap() - r).amax() < 1e-13);
    }
}
