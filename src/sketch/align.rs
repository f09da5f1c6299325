//! Similarity alignment of the template to the sketch (docs/algorithms.md §6).
//!
//! Before it is deformed, the template is moved by a similarity
//! `p ↦ s R p + t` (world space) so that its corresponded vertices project
//! onto their sketch points. The sketch-fitting thesis (Ch. 3, eqs. 3.3–3.30)
//! fits this as three sequential single-axis transforms `M_x(M_y(M_z(v)))`
//! with a scale from squared distances (eq. 3.5) and a penalty-Newton solver
//! per axis; that scheme is biased in scale and cannot recover rotations that
//! mix the axes in one pass (§6.2), so it lives only in the test suite, as an
//! oracle. [`align`] fits the same model jointly (§6.4): the weak-perspective
//! (scaled orthographic) pose
//!
//! `x'_i = s P R_c X_i + τ`,  `R_c = F R`,
//!
//! where `F` is the view frame's rotation (rows u, v, towards the viewer;
//! [`Frame`]), `P` keeps the first two camera coordinates and `τ` is the
//! in-view translation:
//!
//! 1. affine initialisation on centred data, `A = (Σ w x̃' X̃ᵀ)(Σ w X̃ X̃ᵀ)⁻¹`
//!    (2×3), which needs ≥ 4 non-coplanar points;
//! 2. its projection to scaled orthonormal rows: `A = U diag(σ1, σ2) Wᵀ`,
//!    rows `q1, q2` of `U Wᵀ`, `s = (σ1 + σ2)/2`, `R_c = [q1; q2; q1 × q2]`;
//! 3. Levenberg–Marquardt refinement of `(ω, s)` with `R_c ← exp([ω]×) R_c`,
//!    residuals `r_i = s P R_c X̃_i − x̃'_i`, `∂r_i/∂ω = −s P [R_c X̃_i]×`,
//!    `∂r_i/∂s = P R_c X̃_i`. On centred data the translation's Jacobian
//!    columns are orthogonal to these, so `τ = x̄' − s P R_c X̄` is exact at
//!    every step and refining `(ω, s, τ)` jointly would give the same iterates;
//! 4. the depth translation, invisible in the sketch, chosen so a given point
//!    (the caller passes the template's centroid) keeps its depth; the thesis
//!    likewise fixes its `t_y = 0`.
//!
//! Coplanar correspondences (smallest/largest eigenvalue of their weighted
//! covariance below [`COPLANAR_TOL`]) or a rank-deficient affine fit leave the
//! pose ambiguous (weak perspective has a two-fold ambiguity for a plane):
//! then refinement starts from the identity pose (the template as it is) and
//! the result is flagged [`Alignment::coplanar`].
//!
//! [`umeyama`] is the 3D–3D similarity of Umeyama, "Least-squares estimation
//! of transformation parameters between two point patterns", IEEE TPAMI
//! 13(4):376–380, 1991 (§6.4 item 7), for rigid ICP steps and lifted sketches.
//!
//! Both work on data centred and scaled to unit spread, so conditioning does
//! not depend on units or on the distance from the origin; every failure is
//! an [`AlignError`], nothing panics or returns NaN.

use nalgebra::{
    Matrix2x3, Matrix3, Matrix4, Rotation3, SVector, SymmetricEigen, Vector2, Vector3, Vector4,
};
use thiserror::Error;

use super::view::Frame;
use crate::mesh::rotation::best_rotation;

/// Fewest correspondences (with positive weight) [`align`] accepts: the
/// affine initialisation has 8 unknowns, and the thesis asks for 4 too.
pub const MIN_PAIRS: usize = 4;
/// Fewest pairs [`umeyama`] accepts: fewer leave the rotation undetermined.
pub const MIN_PAIRS_3D: usize = 3;
/// Relative eigenvalue (and singular value) below which the correspondences
/// count as coplanar (the affine fit as rank-deficient).
pub const COPLANAR_TOL: f64 = 1e-6;
/// Spread, relative to the largest coordinate, below which points coincide.
const COINCIDENT_TOL: f64 = 1e-12;
/// Most Levenberg–Marquardt steps.
const MAX_ITERATIONS: usize = 100;
/// A step shorter than this (in unit-spread coordinates) has converged.
const STEP_TOL: f64 = 1e-12;
/// Damping past which no step can lower the cost any more.
const MAX_DAMPING: f64 = 1e12;

/// One correspondence: a template point and the sketch point it should
/// project to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pair {
    /// World position of the template point (a vertex).
    pub template: [f64; 3],
    /// Sketch coordinates `(u, v)` in the view's frame.
    pub sketch: [f64; 2],
    /// Non-negative weight; a pair with weight 2 counts as two equal pairs.
    pub weight: f64,
}

impl Pair {
    /// A pair with weight 1.
    pub fn new(template: [f64; 3], sketch: [f64; 2]) -> Pair {
        Pair {
            template,
            sketch,
            weight: 1.0,
        }
    }
}

/// A similarity `p ↦ s R p + t` of world space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Uniform scale `s > 0`.
    pub scale: f64,
    /// Proper rotation `R` (det = +1), in world coordinates.
    pub rotation: Matrix3<f64>,
    /// Translation `t`, in world coordinates.
    pub translation: Vector3<f64>,
}

impl Similarity {
    /// The identity.
    pub fn identity() -> Similarity {
        Similarity {
            scale: 1.0,
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// `s R p + t`.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let q = self.scale * (self.rotation * Vector3::from(p)) + self.translation;
        [q.x, q.y, q.z]
    }

    /// Column-major 4×4 homogeneous matrix `[s R, t; 0, 1]` (glTF's layout).
    pub fn matrix(&self) -> [f64; 16] {
        let mut m = [0.0; 16];
        for c in 0..3 {
            for r in 0..3 {
                m[4 * c + r] = self.scale * self.rotation[(r, c)];
            }
            m[12 + c] = self.translation[c];
        }
        m[15] = 1.0;
        m
    }
}

/// The result of [`align`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// The world-space similarity: `frame.project(apply(X_i)) ≈ x'_i`.
    pub similarity: Similarity,
    /// Weighted root mean square of the residual coordinates
    /// `r_i = project(apply(X_i)) − x'_i` (u and v), in sketch units:
    /// `sqrt(Σ w_i |r_i|² / (2 Σ w_i))`, so noise of deviation σ on each
    /// sketch coordinate gives about σ.
    pub rms: f64,
    /// The correspondences were coplanar (or their affine fit rank-deficient):
    /// the pose was refined from the identity and may be one of two mirror
    /// solutions.
    pub coplanar: bool,
    /// Levenberg–Marquardt steps taken.
    pub iterations: usize,
}

impl Alignment {
    /// `s R p + t` (see [`Similarity::apply`]).
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        self.similarity.apply(p)
    }

    /// Column-major 4×4 matrix of the similarity (see [`Similarity::matrix`]).
    pub fn matrix(&self) -> [f64; 16] {
        self.similarity.matrix()
    }
}

/// Why no alignment could be computed.
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
pub enum AlignError {
    #[error("alignment needs at least {min} correspondences with positive weight, got {count}")]
    TooFewPairs { count: usize, min: usize },
    #[error("correspondence {pair} has a non-finite coordinate")]
    NonFinite { pair: usize },
    #[error("correspondence {pair} has a negative or non-finite weight")]
    BadWeight { pair: usize },
    #[error("the point whose depth is kept has a non-finite coordinate")]
    NonFiniteDepthPoint,
    #[error("the template (source) points coincide")]
    CoincidentSource,
    #[error("the sketch (target) points coincide")]
    CoincidentTarget,
    #[error("{sources} source points but {targets} target points")]
    LengthMismatch { sources: usize, targets: usize },
    #[error(
        "the fitted similarity is degenerate or not finite (coordinates too far apart in scale)"
    )]
    OutOfRange,
}

/// Weighted mean, spread and unit-spread centred copies of a point set.
struct Normalised<const D: usize> {
    /// Weighted centroid (input units).
    mean: SVector<f64, D>,
    /// Weighted RMS distance from the centroid (input units).
    spread: f64,
    /// `(p_i − mean) / spread`.
    points: Vec<SVector<f64, D>>,
}

/// Centres `points` on their `w`-weighted mean (`Σ w = 1`) and scales them to
/// unit weighted RMS spread; `None` when they coincide. Computed on the points
/// divided by their largest coordinate, so no sum overflows.
fn normalise<const D: usize>(points: &[SVector<f64, D>], w: &[f64]) -> Option<Normalised<D>> {
    let m = points.iter().map(|p| p.amax()).fold(0.0, f64::max);
    if !m.is_finite() || m <= 0.0 {
        return None;
    }
    let mut mean = SVector::<f64, D>::zeros();
    for (p, &wi) in points.iter().zip(w) {
        mean += (wi / m) * p;
    }
    let centred: Vec<SVector<f64, D>> = points.iter().map(|p| p / m - mean).collect();
    let rms = centred
        .iter()
        .zip(w)
        .map(|(c, &wi)| wi * c.norm_squared())
        .sum::<f64>()
        .sqrt();
    if rms.is_nan() || rms <= COINCIDENT_TOL {
        return None;
    }
    Some(Normalised {
        mean: mean * m,
        spread: rms * m,
        points: centred.into_iter().map(|c| c / rms).collect(),
    })
}

/// Weighted weak-perspective similarity from ≥ [`MIN_PAIRS`] correspondences
/// in the view `frame` (docs/algorithms.md §6.4; see the module doc).
///
/// `pairs`: #P template points `X_i` (world) with sketch points `x'_i` and
/// weights. `keep_depth_of`: a world point (the template's centroid) whose
/// depth in the frame the similarity leaves unchanged, which fixes the
/// translation along the view direction. Noise-free data from any similarity
/// with ≥ 4 non-coplanar points is recovered exactly.
pub fn align(
    pairs: &[Pair],
    frame: &Frame,
    keep_depth_of: [f64; 3],
) -> Result<Alignment, AlignError> {
    for (pair, p) in pairs.iter().enumerate() {
        if !p.template.iter().chain(&p.sketch).all(|c| c.is_finite()) {
            return Err(AlignError::NonFinite { pair });
        }
        if !(p.weight.is_finite() && p.weight >= 0.0) {
            return Err(AlignError::BadWeight { pair });
        }
    }
    let count = pairs.iter().filter(|p| p.weight > 0.0).count();
    if count < MIN_PAIRS {
        return Err(AlignError::TooFewPairs {
            count,
            min: MIN_PAIRS,
        });
    }
    if !keep_depth_of.iter().all(|c| c.is_finite()) {
        return Err(AlignError::NonFiniteDepthPoint);
    }
    let w = unit_weights(pairs.iter().map(|p| p.weight));
    let xs: Vec<Vector3<f64>> = pairs.iter().map(|p| Vector3::from(p.template)).collect();
    let ys: Vec<Vector2<f64>> = pairs.iter().map(|p| Vector2::from(p.sketch)).collect();
    let x = normalise(&xs, &w).ok_or(AlignError::CoincidentSource)?;
    let y = normalise(&ys, &w).ok_or(AlignError::CoincidentTarget)?;

    let (mut rc, mut s, coplanar) = match affine_start(&x.points, &y.points, &w) {
        Some((rc, s)) => (rc, s, false),
        None => {
            let rc = frame.rotation;
            (rc, identity_scale(&x.points, &y.points, &w, &rc), true)
        }
    };
    let iterations = refine(&x.points, &y.points, &w, &mut rc, &mut s);
    if s < 0.0 {
        // s P R_c = (−s) P diag(−1, −1, 1) R_c: a half turn about the view axis.
        s = -s;
        rc = Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0)) * rc;
    }

    let scale = s * (y.spread / x.spread);
    let rotation = frame.rotation.transpose() * rc;
    let in_view = y.mean - scale * (rc * x.mean).xy();
    let c = Vector3::from(keep_depth_of);
    let depth = frame.depth(keep_depth_of) - scale * (rc * c).z;
    let translation =
        frame.origin + frame.rotation.transpose() * Vector3::new(in_view.x, in_view.y, depth);
    let similarity = Similarity {
        scale,
        rotation,
        translation,
    };
    let rms = pairs
        .iter()
        .zip(&w)
        .map(|(p, &wi)| {
            let q = frame.project(similarity.apply(p.template));
            wi * ((q[0] - p.sketch[0]).powi(2) + (q[1] - p.sketch[1]).powi(2))
        })
        .sum::<f64>();
    let rms = (0.5 * rms).sqrt();
    let finite = scale > 0.0
        && scale.is_finite()
        && translation.iter().all(|v| v.is_finite())
        && rotation.iter().all(|v| v.is_finite())
        && rms.is_finite();
    if !finite {
        return Err(AlignError::OutOfRange);
    }
    Ok(Alignment {
        similarity,
        rms,
        coplanar,
        iterations,
    })
}

/// Weights divided by their sum (after dividing by the largest, so the sum
/// cannot overflow).
fn unit_weights(weights: impl Iterator<Item = f64> + Clone) -> Vec<f64> {
    let max = weights.clone().fold(0.0, f64::max);
    let w: Vec<f64> = weights.map(|wi| wi / max).collect();
    let total: f64 = w.iter().sum();
    w.into_iter().map(|wi| wi / total).collect()
}

/// Steps 1–2 of the module doc: the affine fit projected to `(R_c, s)`;
/// `None` when the template points are coplanar or the fit is rank-deficient.
fn affine_start(x: &[Vector3<f64>], y: &[Vector2<f64>], w: &[f64]) -> Option<(Matrix3<f64>, f64)> {
    let mut cov = Matrix3::zeros();
    let mut cross = Matrix2x3::zeros();
    for ((xi, yi), &wi) in x.iter().zip(y).zip(w) {
        cov += wi * xi * xi.transpose();
        cross += wi * yi * xi.transpose();
    }
    let eig = SymmetricEigen::try_new(cov, f64::EPSILON, 1000)?;
    let (lo, hi) = (eig.eigenvalues.min(), eig.eigenvalues.max());
    if lo.is_nan() || lo <= COPLANAR_TOL * hi {
        return None;
    }
    let a = cross * cov.try_inverse()?;
    let svd = a.try_svd(true, true, f64::EPSILON, 1000)?;
    let (s1, s2) = (svd.singular_values[0], svd.singular_values[1]);
    if s2.is_nan() || s2 <= COPLANAR_TOL * s1 {
        return None;
    }
    let q = svd.u? * svd.v_t?;
    let (q1, q2) = (q.row(0).transpose(), q.row(1).transpose());
    let q3 = q1.cross(&q2);
    let rc = Matrix3::from_rows(&[q1.transpose(), q2.transpose(), q3.transpose()]);
    Some((rc, 0.5 * (s1 + s2)))
}

/// Least-squares scale for a fixed rotation, or 1 (the ratio of the unit
/// spreads) when the projected template gives no usable one.
fn identity_scale(x: &[Vector3<f64>], y: &[Vector2<f64>], w: &[f64], rc: &Matrix3<f64>) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for ((xi, yi), &wi) in x.iter().zip(y).zip(w) {
        let z = (rc * xi).xy();
        num += wi * z.dot(yi);
        den += wi * z.norm_squared();
    }
    let s = num / den;
    if den > COPLANAR_TOL && s.abs() > COPLANAR_TOL {
        s
    } else {
        1.0
    }
}

/// `Σ w_i |s P R_c x_i − y_i|²`.
fn cost(x: &[Vector3<f64>], y: &[Vector2<f64>], w: &[f64], rc: &Matrix3<f64>, s: f64) -> f64 {
    x.iter()
        .zip(y)
        .zip(w)
        .map(|((xi, yi), &wi)| wi * (s * (rc * xi).xy() - yi).norm_squared())
        .sum()
}

/// Step 3 of the module doc: Levenberg–Marquardt on `(ω, s)` with Marquardt's
/// diagonal scaling, `R_c ← exp([ω]×) R_c`. Returns the steps taken.
fn refine(
    x: &[Vector3<f64>],
    y: &[Vector2<f64>],
    w: &[f64],
    rc: &mut Matrix3<f64>,
    s: &mut f64,
) -> usize {
    let mut e = cost(x, y, w, rc, *s);
    let mut damping = 1e-3;
    let mut steps = 0;
    while steps < MAX_ITERATIONS {
        let mut h = Matrix4::zeros();
        let mut g = Vector4::zeros();
        for ((xi, yi), &wi) in x.iter().zip(y).zip(w) {
            let z = *rc * xi;
            let r = *s * z.xy() - yi;
            // Rows of ∂r/∂(ω, s) for the u and v residuals.
            let ju = Vector4::new(0.0, *s * z.z, -*s * z.y, z.x);
            let jv = Vector4::new(-*s * z.z, 0.0, *s * z.x, z.y);
            h += wi * (ju * ju.transpose() + jv * jv.transpose());
            g += wi * (ju * r.x + jv * r.y);
        }
        if g.norm() <= f64::EPSILON * f64::EPSILON {
            break;
        }
        let floor = 1e-9 * h.trace() / 4.0;
        let scaling = Matrix4::from_diagonal(&h.diagonal().map(|d| d.max(floor)));
        let accepted = loop {
            if damping > MAX_DAMPING {
                break None;
            }
            let Some(ch) = (h + damping * scaling).cholesky() else {
                damping *= 10.0;
                continue;
            };
            let d = ch.solve(&-g);
            let trial_r = Rotation3::new(d.xyz()).matrix() * *rc;
            let trial_s = *s + d.w;
            let trial_e = cost(x, y, w, &trial_r, trial_s);
            if trial_e < e {
                damping = (damping / 3.0).max(1e-12);
                break Some((trial_r, trial_s, trial_e, d.norm()));
            }
            damping *= 4.0;
        };
        let Some((nr, ns, ne, step)) = accepted else {
            break;
        };
        *rc = nr;
        *s = ns;
        e = ne;
        steps += 1;
        if step < STEP_TOL {
            break;
        }
    }
    steps
}

/// Least-squares similarity (or rigid motion, `scaling = false`) taking #N
/// `source` points onto #N `target` points: Umeyama 1991, eqs. 40–42
/// (docs/algorithms.md §6.4 item 7). With centred sets and
/// `S = Σ x̃ ỹᵀ`, `R` maximises `tr(R S)` over proper rotations (the SVD
/// with Umeyama's `diag(1, 1, det(U) det(V))` fix, so a mirrored target still
/// gives `det R = +1`), `s = tr(R S) / Σ |x̃|²` and `t = ȳ − s R x̄`.
pub fn umeyama(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    scaling: bool,
) -> Result<Similarity, AlignError> {
    if source.len() != target.len() {
        return Err(AlignError::LengthMismatch {
            sources: source.len(),
            targets: target.len(),
        });
    }
    if source.len() < MIN_PAIRS_3D {
        return Err(AlignError::TooFewPairs {
            count: source.len(),
            min: MIN_PAIRS_3D,
        });
    }
    for (pair, (a, b)) in source.iter().zip(target).enumerate() {
        if !a.iter().chain(b).all(|c| c.is_finite()) {
            return Err(AlignError::NonFinite { pair });
        }
    }
    let w = vec![1.0 / source.len() as f64; source.len()];
    let xs: Vec<Vector3<f64>> = source.iter().map(|&p| Vector3::from(p)).collect();
    let ys: Vec<Vector3<f64>> = target.iter().map(|&p| Vector3::from(p)).collect();
    let x = normalise(&xs, &w).ok_or(AlignError::CoincidentSource)?;
    let y = normalise(&ys, &w).ok_or(AlignError::CoincidentTarget)?;
    let mut s = Matrix3::zeros();
    for ((xi, yi), &wi) in x.points.iter().zip(&y.points).zip(&w) {
        s += wi * xi * yi.transpose();
    }
    // `best_rotation` maximises tr(R S) for S = Σ e e'ᵀ, mapping e onto e'.
    let rotation = best_rotation(&s);
    let scale = if scaling {
        (rotation * s).trace() * (y.spread / x.spread)
    } else {
        1.0
    };
    let translation = y.mean - scale * (rotation * x.mean);
    let finite = scale > 0.0 && scale.is_finite() && translation.iter().all(|v| v.is_finite());
    if !finite {
        return Err(AlignError::OutOfRange);
    }
    Ok(Similarity {
        scale,
        rotation,
        translation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sketch::view::{Plane, View};

    /// Ten fixed, non-coplanar template points.
    fn points() -> Vec<[f64; 3]> {
        vec![
            [0.3, -1.2, 0.8],
            [1.5, 0.4, -0.6],
            [-0.9, 0.7, 1.1],
            [0.2, 1.8, 0.1],
            [-1.4, -0.5, -0.9],
            [0.8, -0.3, 1.7],
            [-0.2, 0.1, -1.5],
            [1.1, 1.2, 0.9],
            [-0.7, -1.6, 0.4],
            [0.5, 0.6, -0.2],
        ]
    }

    fn rot(axis_angle: [f64; 3]) -> Matrix3<f64> {
        *Rotation3::new(Vector3::from(axis_angle)).matrix()
    }

    fn centroid(p: &[[f64; 3]]) -> [f64; 3] {
        let n = p.len() as f64;
        let s = p
            .iter()
            .fold([0.0; 3], |a, q| [a[0] + q[0], a[1] + q[1], a[2] + q[2]]);
        [s[0] / n, s[1] / n, s[2] / n]
    }

    fn views() -> Vec<View> {
        vec![
            View::Plane(Plane::Xz),
            View::Plane(Plane::Xy),
            View::Plane(Plane::Yz),
            View::Orthographic {
                eye: [3.0, -2.0, 1.5],
                target: [0.4, 0.2, -0.3],
                up: [0.1, 0.3, 1.0],
            },
        ]
    }

    /// The pairs the similarity `truth` gives in `frame`.
    fn pairs_of(truth: &Similarity, frame: &Frame, x: &[[f64; 3]]) -> Vec<Pair> {
        x.iter()
            .map(|&p| Pair::new(p, frame.project(truth.apply(p))))
            .collect()
    }

    #[test]
    fn noise_free_similarities_are_recovered_exactly_in_every_view() {
        let x = points();
        let c = centroid(&x);
        let rotations = [
            [0.9, 0.0, 0.0],
            [0.0, -1.3, 0.0],
            [0.0, 0.0, 2.2],
            [0.7, 0.3, -0.9],
            [-1.1, 2.0, 0.4],
            [0.0; 3],
        ];
        for view in views() {
            let frame = Frame::new(&view).unwrap();
            for w in rotations {
                let truth = Similarity {
                    scale: 1.7,
                    rotation: rot(w),
                    translation: Vector3::new(0.5, -2.0, 0.75),
                };
                let a = align(&pairs_of(&truth, &frame, &x), &frame, c).unwrap();
                let s = a.similarity;
                let tag = format!("{view:?} {w:?}");
                assert!(!a.coplanar, "{tag}");
                assert!((s.scale - 1.7).abs() < 1e-10, "{tag}: {}", s.scale);
                assert!((s.rotation - truth.rotation).amax() < 1e-10, "{tag}");
                assert!((s.rotation.determinant() - 1.0).abs() < 1e-12);
                assert!(a.rms < 1e-10, "{tag}: {}", a.rms);
                // The in-view translation is the true one; along the view the
                // centroid keeps its depth.
                let (t, t0) = (s.translation, truth.translation);
                let dt = frame.rotation * (t - t0);
                assert!(dt.x.abs() < 1e-10 && dt.y.abs() < 1e-10, "{tag}");
                assert!(
                    (frame.depth(s.apply(c)) - frame.depth(c)).abs() < 1e-10,
                    "{tag}"
                );
                for p in &x {
                    let (q, q0) = (frame.project(s.apply(*p)), frame.project(truth.apply(*p)));
                    assert!((q[0] - q0[0]).abs() < 1e-10 && (q[1] - q0[1]).abs() < 1e-10);
                }
            }
        }
    }

    #[test]
    fn matrix_is_the_column_major_form_of_apply() {
        let s = Similarity {
            scale: 2.5,
            rotation: rot([0.4, -1.2, 2.0]),
            translation: Vector3::new(1.0, 2.0, 3.0),
        };
        let m = s.matrix();
        let p = [0.3, -0.7, 1.9];
        let q = s.apply(p);
        for r in 0..3 {
            let v = m[r] * p[0] + m[4 + r] * p[1] + m[8 + r] * p[2] + m[12 + r];
            assert!((v - q[r]).abs() < 1e-14);
        }
        assert_eq!([m[3], m[7], m[11], m[15]], [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(Similarity::identity().apply(p), p);
    }

    #[test]
    fn umeyama_recovers_similarities_and_never_reflects() {
        let x = points();
        let truth = Similarity {
            scale: 2.5,
            rotation: rot([0.4, -1.2, 2.0]),
            translation: Vector3::new(1.0, 2.0, 3.0),
        };
        let y: Vec<[f64; 3]> = x.iter().map(|&p| truth.apply(p)).collect();
        let s = umeyama(&x, &y, true).unwrap();
        assert!((s.scale - 2.5).abs() < 1e-12);
        assert!((s.rotation - truth.rotation).amax() < 1e-12);
        assert!((s.translation - truth.translation).amax() < 1e-12);

        let rigid = Similarity {
            scale: 1.0,
            ..truth
        };
        let y: Vec<[f64; 3]> = x.iter().map(|&p| rigid.apply(p)).collect();
        let s = umeyama(&x, &y, false).unwrap();
        assert_eq!(s.scale, 1.0);
        assert!((s.rotation - rigid.rotation).amax() < 1e-12);
        assert!((s.translation - rigid.translation).amax() < 1e-12);

        let mirrored: Vec<[f64; 3]> = x.iter().map(|p| [p[0], p[1], -p[2]]).collect();
        let s = umeyama(&x, &mirrored, true).unwrap();
        assert!((s.rotation.determinant() - 1.0).abs() < 1e-12);
        assert!((s.rotation * s.rotation.transpose() - Matrix3::identity()).amax() < 1e-12);
    }

    #[test]
    fn umeyama_refuses_degenerate_input() {
        let x = points();
        assert_eq!(
            umeyama(&x, &x[..9], true),
            Err(AlignError::LengthMismatch {
                sources: 10,
                targets: 9
            })
        );
        assert_eq!(
            umeyama(&x[..2], &x[..2], true),
            Err(AlignError::TooFewPairs { count: 2, min: 3 })
        );
        let mut bad = x.clone();
        bad[4][1] = f64::NAN;
        assert_eq!(
            umeyama(&x, &bad, true),
            Err(AlignError::NonFinite { pair: 4 })
        );
        assert_eq!(
            umeyama(&[[1.0; 3]; 5], &x[..5], true),
            Err(AlignError::CoincidentSource)
        );
        assert_eq!(
            umeyama(&x[..5], &[[2.0; 3]; 5], false),
            Err(AlignError::CoincidentTarget)
        );
    }

    #[test]
    fn degenerate_correspondences_are_typed_errors() {
        let frame = Frame::new(&View::default()).unwrap();
        let x = points();
        let pairs: Vec<Pair> = x.iter().map(|&p| Pair::new(p, [p[0], p[2]])).collect();
        let c = centroid(&x);
        assert_eq!(
            align(&pairs[..3], &frame, c),
            Err(AlignError::TooFewPairs { count: 3, min: 4 })
        );
        let mut zeroed = pairs.clone();
        for p in &mut zeroed[..7] {
            p.weight = 0.0;
        }
        assert_eq!(
            align(&zeroed, &frame, c),
            Err(AlignError::TooFewPairs { count: 3, min: 4 })
        );
        let mut bad = pairs.clone();
        bad[5].sketch[0] = f64::INFINITY;
        assert_eq!(
            align(&bad, &frame, c),
            Err(AlignError::NonFinite { pair: 5 })
        );
        let mut bad = pairs.clone();
        bad[2].weight = -1.0;
        assert_eq!(
            align(&bad, &frame, c),
            Err(AlignError::BadWeight { pair: 2 })
        );
        bad[2].weight = f64::NAN;
        assert_eq!(
            align(&bad, &frame, c),
            Err(AlignError::BadWeight { pair: 2 })
        );
        assert_eq!(
            align(&pairs, &frame, [0.0, f64::NAN, 0.0]),
            Err(AlignError::NonFiniteDepthPoint)
        );
        let same: Vec<Pair> = pairs
            .iter()
            .map(|p| Pair::new([0.1, 0.2, 0.3], p.sketch))
            .collect();
        assert_eq!(align(&same, &frame, c), Err(AlignError::CoincidentSource));
        let dot: Vec<Pair> = pairs
            .iter()
            .map(|p| Pair::new(p.template, [4.0, 4.0]))
            .collect();
        assert_eq!(align(&dot, &frame, c), Err(AlignError::CoincidentTarget));
    }

    #[test]
    fn coplanar_and_collinear_sets_are_flagged_and_stay_finite() {
        let frame = Frame::new(&View::default()).unwrap();
        let truth = Similarity {
            scale: 1.3,
            rotation: rot([0.2, 0.1, -0.3]),
            translation: Vector3::new(0.2, 0.0, -0.4),
        };
        // A plane through the template (z = 0.5 x − 0.2 y): the pose from the
        // identity converges to a zero-residual one.
        let plane: Vec<[f64; 3]> = points()
            .into_iter()
            .map(|p| [p[0], p[1], 0.5 * p[0] - 0.2 * p[1]])
            .collect();
        let a = align(&pairs_of(&truth, &frame, &plane), &frame, centroid(&plane)).unwrap();
        assert!(a.coplanar);
        assert!(a.rms < 1e-9, "{}", a.rms);
        assert!((a.similarity.rotation.determinant() - 1.0).abs() < 1e-12);
        // Nearly a half turn about the view axis: the identity start has a
        // negative scale, which the result turns into a proper pose.
        let half = Similarity {
            rotation: rot([0.0, 3.0, 0.0]),
            ..truth
        };
        let a = align(&pairs_of(&half, &frame, &plane), &frame, centroid(&plane)).unwrap();
        assert!(
            a.coplanar && a.rms < 1e-9 && a.similarity.scale > 0.0,
            "{a:?}"
        );
        assert!((a.similarity.scale - 1.3).abs() < 1e-9);
        assert!((a.similarity.rotation.determinant() - 1.0).abs() < 1e-12);

        // Collinear points: the rotation about the line is free, still finite.
        let line: Vec<[f64; 3]> = (0..6)
            .map(|i| [i as f64, 2.0 * i as f64, -(i as f64)])
            .collect();
        let a = align(&pairs_of(&truth, &frame, &line), &frame, centroid(&line)).unwrap();
        assert!(a.coplanar);
        assert!(a.rms < 1e-9, "{}", a.rms);
        let m = a.matrix();
        assert!(m.iter().all(|v| v.is_finite()));

        // Sketch points on a line with a non-coplanar template: a rank-1
        // affine fit, flagged, finite.
        let x = points();
        let flat: Vec<Pair> = x.iter().map(|&p| Pair::new(p, [p[0], 0.0])).collect();
        let a = align(&flat, &frame, centroid(&x)).unwrap();
        assert!(a.coplanar);
        assert!(a.rms.is_finite() && a.similarity.scale > 0.0);
    }
}
