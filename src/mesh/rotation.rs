//! Rotation fitting: the rotation closest to a 3×3 covariance of rest and
//! deformed edges (the orthogonal Procrustes problem, Kabsch 1976; the
//! weighted form of ARAP's local step, Sorkine 2009, libigl's
//! `fit_rotations`), by SVD with the reflection fix, or warm-started by a
//! certified Newton iteration on SO(3) (quaternion retraction) that falls
//! back to the SVD. Shared by the ARAP local step, free parts following the
//! deformation, the similarity alignment of sketches and the turning of
//! authored normals on export.
//!
//! Shapes: a covariance is a 3×3 matrix `S = Σ_j w_j e_j e'_jᵀ` over the
//! spokes of one vertex (rest edge `e_j`, deformed edge `e'_j`, weight
//! `w_j`); the answer `R ∈ SO(3)` maximises `tr(R S)`, i.e. minimises
//! `Σ_j w_j ‖e'_j − R e_j‖²` (docs/algorithms.md §4.2).

use nalgebra::Matrix3;

/// Rotation `R ∈ SO(3)` maximising `tr(R S)` for a 3×3 covariance
/// `S = Σ_j w_j e_j e'_jᵀ` (Sorkine 2009, docs/algorithms.md §4.2): with
/// `S = U Σ Vᵀ`, `R = V Uᵀ`; when `det R < 0` the column of `U` for the
/// smallest singular value is negated (CGAL's reflection fix). Returns the
/// identity for a non-finite `S` or if the SVD does not converge.
pub fn best_rotation(s: &Matrix3<f64>) -> Matrix3<f64> {
    if !s.iter().all(|x| x.is_finite()) {
        return Matrix3::identity();
    }
    let Some(svd) = s.try_svd(true, true, f64::EPSILON, 1000) else {
        return Matrix3::identity();
    };
    let (Some(mut u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Matrix3::identity();
    };
    let mut r = v_t.transpose() * u.transpose();
    if r.determinant() < 0.0 {
        let sv = svd.singular_values;
        let mut smallest = 0;
        for k in 1..3 {
            if sv[k] < sv[smallest] {
                smallest = k;
            }
        }
        u.column_mut(smallest).neg_mut();
        r = v_t.transpose() * u.transpose();
    }
    r
}

/// Covariance `S = Σ_j w_j e_j e'_jᵀ` (docs/algorithms.md §4.2) of the
/// spokes `(e_j, w_j, e'_j)` of one vertex: rest edge, weight, deformed edge.
#[inline]
pub fn covariance(spokes: impl Iterator<Item = ([f64; 3], f64, [f64; 3])>) -> Matrix3<f64> {
    let mut s = [0.0f64; 9];
    for (e, w, d) in spokes {
        let we = [w * e[0], w * e[1], w * e[2]];
        for a in 0..3 {
            for b in 0..3 {
                s[3 * a + b] += we[a] * d[b];
            }
        }
    }
    Matrix3::new(s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8])
}

/// Newton steps allowed before [`best_rotation_from`] falls back to the SVD.
const NEWTON_STEPS: usize = 8;
/// Newton stops once the rotation update is below this angle (radians).
const NEWTON_STEP_TOL: f64 = 1e-11;
/// Smallest pivot of `tr(A) I − sym(A)` accepted, relative to `‖S‖_F`.
const NEWTON_MARGIN: f64 = 1e-4;

/// Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method).
fn quat_from_matrix(r: &Matrix3<f64>) -> [f64; 4] {
    let t = r[(0, 0)] + r[(1, 1)] + r[(2, 2)];
    let q = if t > 0.0 {
        let s = 2.0 * (t + 1.0).sqrt();
        [
            0.25 * s,
            (r[(2, 1)] - r[(1, 2)]) / s,
            (r[(0, 2)] - r[(2, 0)]) / s,
            (r[(1, 0)] - r[(0, 1)]) / s,
        ]
    } else if r[(0, 0)] > r[(1, 1)] && r[(0, 0)] > r[(2, 2)] {
        let s = 2.0 * (1.0 + r[(0, 0)] - r[(1, 1)] - r[(2, 2)]).max(0.0).sqrt();
        [
            (r[(2, 1)] - r[(1, 2)]) / s,
            0.25 * s,
            (r[(0, 1)] + r[(1, 0)]) / s,
            (r[(0, 2)] + r[(2, 0)]) / s,
        ]
    } else if r[(1, 1)] > r[(2, 2)] {
        let s = 2.0 * (1.0 + r[(1, 1)] - r[(0, 0)] - r[(2, 2)]).max(0.0).sqrt();
        [
            (r[(0, 2)] - r[(2, 0)]) / s,
            (r[(0, 1)] + r[(1, 0)]) / s,
            0.25 * s,
            (r[(1, 2)] + r[(2, 1)]) / s,
        ]
    } else {
        let s = 2.0 * (1.0 + r[(2, 2)] - r[(0, 0)] - r[(1, 1)]).max(0.0).sqrt();
        [
            (r[(1, 0)] - r[(0, 1)]) / s,
            (r[(0, 2)] + r[(2, 0)]) / s,
            (r[(1, 2)] + r[(2, 1)]) / s,
            0.25 * s,
        ]
    };
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n.is_finite() && n > 0.5 {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    } else {
        [1.0, 0.0, 0.0, 0.0]
    }
}

/// Rotation matrix of a unit quaternion (w, x, y, z).
fn matrix_from_quat(q: &[f64; 4]) -> Matrix3<f64> {
    let [w, x, y, z] = *q;
    Matrix3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

/// Newton's method for `max_R tr(R S)` on SO(3) from `guess`; `None` when it
/// does not certify the maximum (then the SVD is used).
///
/// With `A = R S` and the update `R ← exp([ω]×) R`, the second-order model is
/// `tr A + gᵀω − ½ ωᵀ H ω` with `g = (A₂₃ − A₃₂, A₃₁ − A₁₃, A₁₂ − A₂₁)` and
/// `H = tr(A) I − sym(A)`, so `ω = H⁻¹ g` (the step is applied through the
/// quaternion `(1, ω/2)`, a retraction that keeps `R` exactly orthonormal).
/// At a critical point `A` is symmetric with eigenvalues `±σ_k`, and `H`
/// positive definite (all pairwise sums of those eigenvalues `> 0`) holds only
/// at the maximiser with `det R = +1` — the SVD answer with the reflection
/// fix. So convergence with `H` safely positive definite certifies the
/// result; otherwise (rank ≤ 1 or nearly degenerate `S`, a far guess) `None`.
fn newton_rotation(s: &Matrix3<f64>, guess: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let scale = s.norm();
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    let margin = NEWTON_MARGIN * scale;
    let mut q = quat_from_matrix(guess);
    for _ in 0..NEWTON_STEPS {
        let r = matrix_from_quat(&q);
        let a = r * s;
        let g = [
            a[(1, 2)] - a[(2, 1)],
            a[(2, 0)] - a[(0, 2)],
            a[(0, 1)] - a[(1, 0)],
        ];
        let t = a[(0, 0)] + a[(1, 1)] + a[(2, 2)];
        let h00 = t - a[(0, 0)];
        let h11 = t - a[(1, 1)];
        let h22 = t - a[(2, 2)];
        let h01 = -0.5 * (a[(0, 1)] + a[(1, 0)]);
        let h02 = -0.5 * (a[(0, 2)] + a[(2, 0)]);
        let h12 = -0.5 * (a[(1, 2)] + a[(2, 1)]);
        // LDLᵀ of H with a positive-definiteness margin.
        let d0 = h00;
        // `d > margin` is false for NaN too.
        let pd = |d: f64| d > margin;
        if !pd(d0) {
            return None;
        }
        let l10 = h01 / d0;
        let l20 = h02 / d0;
        let d1 = h11 - l10 * h01;
        if !pd(d1) {
            return None;
        }
        let l21 = (h12 - l20 * h01) / d1;
        let d2 = h22 - l20 * h02 - l21 * l21 * d1;
        if !pd(d2) {
            return None;
        }
        let y1 = g[1] - l10 * g[0];
        let y2 = g[2] - l20 * g[0] - l21 * y1;
        let w2 = y2 / d2;
        let w1 = y1 / d1 - l21 * w2;
        let w0 = g[0] / d0 - l10 * w1 - l20 * w2;
        // q ← (1, ω/2) ⊗ q, normalised.
        let (dx, dy, dz) = (0.5 * w0, 0.5 * w1, 0.5 * w2);
        let [qw, qx, qy, qz] = q;
        let nq = [
            qw - (dx * qx + dy * qy + dz * qz),
            qx + dx * qw + (dy * qz - dz * qy),
            qy + dy * qw + (dz * qx - dx * qz),
            qz + dz * qw + (dx * qy - dy * qx),
        ];
        let n = (nq[0] * nq[0] + nq[1] * nq[1] + nq[2] * nq[2] + nq[3] * nq[3]).sqrt();
        if !(n.is_finite() && n > 0.0) {
            return None;
        }
        q = [nq[0] / n, nq[1] / n, nq[2] / n, nq[3] / n];
        if w0 * w0 + w1 * w1 + w2 * w2 < NEWTON_STEP_TOL * NEWTON_STEP_TOL {
            return Some(matrix_from_quat(&q));
        }
    }
    None
}

/// [`best_rotation`] warm-started from `guess` (the previous rotation): a
/// few certified Newton steps (see `newton_rotation`), falling back to the
/// SVD when they do not certify the maximum. Same result as
/// [`best_rotation`] to ~1e-12, several times faster when `guess` is close.
pub fn best_rotation_from(s: &Matrix3<f64>, guess: &Matrix3<f64>) -> Matrix3<f64> {
    newton_rotation(s, guess).unwrap_or_else(|| best_rotation(s))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    /// A deterministic generator of numbers in [-1, 1).
    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    #[test]
    fn reflection_guard_gives_proper_maximising_rotations() {
        let mut rnd = uniform(12345);
        let mut cases = vec![
            Matrix3::from_diagonal(&Vector3::new(1.0, 2.0, -3.0)),
            Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0)),
            // Rank 2 (a planar one-ring) and rank 1.
            Matrix3::new(1.0, 0.2, 0.0, 0.3, 2.0, 0.0, 0.0, 0.0, 0.0),
            Matrix3::new(1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        ];
        while cases.len() < 200 {
            let s = Matrix3::from_fn(|_, _| rnd());
            if s.determinant() < 0.0 {
                cases.push(s);
            }
        }
        for s in &cases {
            let r = best_rotation(s);
            assert!(
                (r.determinant() - 1.0).abs() < 1e-12,
                "det {}",
                r.determinant()
            );
            assert!((r.transpose() * r - Matrix3::identity()).abs().max() < 1e-12);
            // R maximises tr(R S) over SO(3): compare with random rotations near R and far.
            let best = (r * s).trace();
            for k in 0..20 {
                let axis = Vector3::new(rnd(), rnd(), rnd());
                let angle = if k < 10 { 1e-3 * rnd() } else { 3.0 * rnd() };
                let q = Rotation3::from_scaled_axis(axis.normalize() * angle).matrix() * r;
                assert!((q * s).trace() <= best + 1e-12);
            }
        }
        // The warm-started Newton path gives the SVD answer from any guess.
        for s in &cases[4..] {
            let r = best_rotation(s);
            for k in 0..5 {
                let axis = Vector3::new(rnd(), rnd(), rnd());
                let angle = [0.0, 1e-3, 0.1, 1.0, 3.0][k];
                let guess = Rotation3::from_scaled_axis(axis.normalize() * angle).matrix() * r;
                let rf = best_rotation_from(s, &guess);
                assert!((rf - r).abs().max() < 1e-9, "guess at {angle} rad");
            }
        }
        // Non-finite input is not propagated.
        let nan = Matrix3::from_element(f64::NAN);
        assert_eq!(best_rotation(&nan), Matrix3::identity());
        assert_eq!(
            best_rotation_from(&nan, &Matrix3::identity()),
            Matrix3::identity()
        );
    }

    #[test]
    fn quaternions_round_trip_on_every_branch() {
        let mut rnd = uniform(7);
        // Angles near 0 and near π exercise each of Shepperd's four branches.
        let mut rotations = vec![Matrix3::identity()];
        for axis in [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()] {
            rotations.push(*Rotation3::from_axis_angle(&axis, std::f64::consts::PI).matrix());
            rotations.push(*Rotation3::from_axis_angle(&axis, 3.0).matrix());
        }
        for _ in 0..50 {
            let axis = Vector3::new(rnd(), rnd(), rnd()).normalize();
            rotations.push(*Rotation3::from_scaled_axis(axis * 3.1 * rnd()).matrix());
        }
        for r in &rotations {
            let q = quat_from_matrix(r);
            let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-12);
            assert!((matrix_from_quat(&q) - r).abs().max() < 1e-12, "{r}");
        }
    }

    #[test]
    fn covariance_of_rotated_spokes_recovers_the_rotation() {
        let r0 = *Rotation3::from_axis_angle(&Vector3::z_axis(), 0.7).matrix();
        let rest = [
            [1.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.0, 0.0, 0.5],
            [1.0, 1.0, 1.0],
        ];
        let weights = [1.0, 0.5, 2.0, 0.25];
        let spokes = rest.iter().zip(&weights).map(|(e, &w)| {
            let d = r0 * Vector3::new(e[0], e[1], e[2]);
            (*e, w, [d[0], d[1], d[2]])
        });
        let s = covariance(spokes);
        // S = Σ w e (R0 e)ᵀ, so S_ab = Σ w e_a (R0 e)_b: check one entry by hand.
        let want01: f64 = rest
            .iter()
            .zip(&weights)
            .map(|(e, w)| w * e[0] * (r0 * Vector3::new(e[0], e[1], e[2]))[1])
            .sum();
        assert!((s[(0, 1)] - want01).abs() < 1e-14);
        assert!((best_rotation(&s) - r0).abs().max() < 1e-12);
        assert!(
            (best_rotation_from(&s, &Matrix3::identity()) - r0)
                .abs()
                .max()
                < 1e-12
        );
    }
}
