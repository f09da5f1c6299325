//! The rotation that best fits a set of rest edges to their deformed ones
//! (the orthogonal Procrustes problem, Kabsch 1976; Sorkine 2009 for the
//! weighted form ARAP uses): shared by the ARAP local step, the similarity
//! alignment of sketches and the rotation of authored normals on export.
//! The warm-started variant lives with ARAP (`deform::rotations`).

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
