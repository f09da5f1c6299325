//! The sketch alignment (`sketch::align`) against the sketch-fitting thesis'
//! own formulation and the §6 tests of docs/algorithms.md.
//!
//! The thesis (Ch. 3) is implemented here literally, as an oracle: the
//! sketch lies in the XZ plane with y as depth, the template moves by
//! `v' = M_x(M_y(M_z(v)))` with `M_k(v) = R_k(s_k v) + T_k` (eqs. 3.3, 3.4),
//! the scale comes from squared distances (eq. 3.5), and each single-axis
//! fit (eqs. 3.8–3.17) is solved by the quadratic-penalty method with
//! continuation and Newton with line search (eqs. 3.21–3.30). Beside it sit
//! the closed forms of §6.3. Reference figures come from the numpy oracle
//! `tests/oracle/numpy/t5_align.py`.

use deformd::sketch::align::{align, Alignment, Pair, Similarity};
use deformd::sketch::{Frame, Plane, View};
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector3};

/// xorshift64* with Box–Muller normals: a fixed sequence, so a failure reproduces.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    /// Uniform in (0, 1).
    fn uniform(&mut self) -> f64 {
        ((self.next() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
    fn points(&mut self, n: usize) -> Vec<[f64; 3]> {
        (0..n)
            .map(|_| [self.normal(), self.normal(), self.normal()])
            .collect()
    }
    /// A rotation about a random axis by an angle in [0.5, 2.5] rad.
    fn rotation(&mut self) -> Matrix3<f64> {
        let axis = Vector3::new(self.normal(), self.normal(), self.normal()).normalize();
        *Rotation3::new(axis * self.range(0.5, 2.5)).matrix()
    }
}

fn xz() -> Frame {
    Frame::new(&View::Plane(Plane::Xz)).unwrap()
}

fn centroid(p: &[[f64; 3]]) -> [f64; 3] {
    let n = p.len() as f64;
    let s = p
        .iter()
        .fold([0.0; 3], |a, q| [a[0] + q[0], a[1] + q[1], a[2] + q[2]]);
    [s[0] / n, s[1] / n, s[2] / n]
}

/// Correspondences that the world similarity `truth` gives in the xz view,
/// plus independent normal noise of deviation `sigma` on the sketch points.
fn pairs_of(truth: &Similarity, x: &[[f64; 3]], sigma: f64, rng: &mut Rng) -> Vec<Pair> {
    x.iter()
        .map(|&p| {
            let q = xz().project(truth.apply(p));
            Pair::new(
                p,
                [q[0] + sigma * rng.normal(), q[1] + sigma * rng.normal()],
            )
        })
        .collect()
}

/// RMS of the sketch residual coordinates of world points moved to `moved`
/// against the pairs (as `Alignment::rms`).
fn residual(moved: &[[f64; 3]], pairs: &[Pair]) -> f64 {
    let sum: f64 = moved
        .iter()
        .zip(pairs)
        .map(|(m, p)| (m[0] - p.sketch[0]).powi(2) + (m[2] - p.sketch[1]).powi(2))
        .sum();
    (sum / (2 * pairs.len()) as f64).sqrt()
}

fn joint(pairs: &[Pair]) -> Alignment {
    let x: Vec<[f64; 3]> = pairs.iter().map(|p| p.template).collect();
    align(pairs, &xz(), centroid(&x)).unwrap()
}

fn joint_residual(a: &Alignment, pairs: &[Pair]) -> f64 {
    let moved: Vec<[f64; 3]> = pairs.iter().map(|p| a.apply(p.template)).collect();
    residual(&moved, pairs)
}

/// Angle of the rotation `aᵀ b`, in degrees.
fn angle_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let c = (((a.transpose() * b).trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    c.acos().to_degrees()
}

// ---------------------------------------------------------------------------
// The thesis' formulation (oracle).

/// The axis of one of the thesis' single-axis transforms.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Axis {
    X,
    Y,
    Z,
}

/// `R_k(θ)`, the right-handed rotation about axis `k`: about X it maps
/// `z ↦ sin θ y + cos θ z` (eq. 3.11), about Y `x ↦ cos θ x + sin θ z`
/// (eq. 3.13), about Z `x ↦ cos θ x − sin θ y` (eq. 3.17).
fn axis_rotation(k: Axis, theta: f64) -> Matrix3<f64> {
    let axis = match k {
        Axis::X => Vector3::x_axis(),
        Axis::Y => Vector3::y_axis(),
        Axis::Z => Vector3::z_axis(),
    };
    *Rotation3::from_axis_angle(&axis, theta).matrix()
}

/// One single-axis subproblem as linear least squares `min |M v − b|²` in
/// `v = (C, S, translations…)`, subject to `C² + S² = 1`, together with the
/// translation the thesis fixes beforehand by a mean.
struct Subproblem {
    m: DMatrix<f64>,
    b: DVector<f64>,
}

/// The rows of eqs. 3.8–3.17 for points `p` (already scaled) and sketch
/// points `q = (x', z')`:
/// - about X (3.8–3.11): `t_x = mean(x' − x)`, then `S y + C z + t_z − z'`,
///   `v = (C, S, t_z)`;
/// - about Y (3.13): `C x + S z + t_x − x'` and `−S x + C z + t_z − z'`,
///   `v = (C, S, t_x, t_z)`;
/// - about Z (3.15–3.17): `t_z = mean(z' − z)`, then `C x − S y + t_x − x'`,
///   `v = (C, S, t_x)`.
fn subproblem(k: Axis, p: &[[f64; 3]], q: &[[f64; 2]]) -> Subproblem {
    let n = p.len();
    match k {
        Axis::X => Subproblem {
            m: DMatrix::from_fn(n, 3, |i, j| [p[i][2], p[i][1], 1.0][j]),
            b: DVector::from_fn(n, |i, _| q[i][1]),
        },
        Axis::Y => Subproblem {
            m: DMatrix::from_fn(2 * n, 4, |r, j| {
                let [x, _, z] = p[r / 2];
                if r % 2 == 0 {
                    [x, z, 1.0, 0.0][j]
                } else {
                    [z, -x, 0.0, 1.0][j]
                }
            }),
            b: DVector::from_fn(2 * n, |r, _| q[r / 2][r % 2]),
        },
        Axis::Z => Subproblem {
            m: DMatrix::from_fn(n, 3, |i, j| [p[i][0], -p[i][1], 1.0][j]),
            b: DVector::from_fn(n, |i, _| q[i][0]),
        },
    }
}

/// The quadratic-penalty function `φ = f + (C² + S² − 1)²/(2μ)`.
fn phi(sp: &Subproblem, v: &DVector<f64>, mu: f64) -> f64 {
    let c = v[0] * v[0] + v[1] * v[1] - 1.0;
    (&sp.m * v - &sp.b).norm_squared() + c * c / (2.0 * mu)
}

/// Gradient and Hessian of φ (eqs. 3.23–3.30): `∇f = 2 Mᵀ(M v − b)`,
/// `∇²f = 2 MᵀM`, plus the penalty terms `2C(C² + S² − 1)/μ`,
/// `2S(C² + S² − 1)/μ`, `(6C² + 2S² − 2)/μ`, `4CS/μ`, `(2C² + 6S² − 2)/μ`.
fn phi_derivatives(sp: &Subproblem, v: &DVector<f64>, mu: f64) -> (DVector<f64>, DMatrix<f64>) {
    let (cc, ss) = (v[0], v[1]);
    let c = cc * cc + ss * ss - 1.0;
    let mut g = 2.0 * sp.m.transpose() * (&sp.m * v - &sp.b);
    let mut h = 2.0 * sp.m.transpose() * &sp.m;
    g[0] += 2.0 * cc * c / mu;
    g[1] += 2.0 * ss * c / mu;
    h[(0, 0)] += (6.0 * cc * cc + 2.0 * ss * ss - 2.0) / mu;
    h[(1, 1)] += (2.0 * cc * cc + 6.0 * ss * ss - 2.0) / mu;
    h[(0, 1)] += 4.0 * cc * ss / mu;
    h[(1, 0)] += 4.0 * cc * ss / mu;
    (g, h)
}

/// Newton steps after which a continuation step counts as hard.
const HARD_STEPS: usize = 5;

/// The thesis' solver: for a decreasing penalty parameter μ, minimise φ by
/// Newton's method with a backtracking (Armijo) line search from the last
/// solution; μ shrinks by 0.7 after a hard minimisation (more than
/// `HARD_STEPS` Newton steps or any backtracking) and by 0.1 after an easy
/// one, until μ < 1e-12. Starts at θ = 0, translations 0.
fn penalty_newton(sp: &Subproblem) -> DVector<f64> {
    let mut v = DVector::zeros(sp.m.ncols());
    v[0] = 1.0;
    let mut mu = 1.0;
    loop {
        let mut steps = 0;
        let mut backtracked = false;
        for _ in 0..100 {
            let (g, h) = phi_derivatives(sp, &v, mu);
            let mut d = h.lu().solve(&-&g).unwrap_or_else(|| -&g);
            if g.dot(&d) >= 0.0 {
                d = -&g;
            }
            let f0 = phi(sp, &v, mu);
            let mut alpha = 1.0;
            while phi(sp, &(&v + alpha * &d), mu) > f0 + 1e-4 * alpha * g.dot(&d) && alpha > 1e-12 {
                alpha *= 0.5;
                backtracked = true;
            }
            v += alpha * &d;
            steps += 1;
            if (alpha * d.norm()) < 1e-15 * (1.0 + v.norm()) {
                break;
            }
        }
        if mu < 1e-12 {
            return v;
        }
        mu *= if steps > HARD_STEPS || backtracked {
            0.7
        } else {
            0.1
        };
    }
}

/// One single-axis fit of the thesis, `M_k`, applied to the scaled points
/// `p`: returns θ and the moved points (y translation 0, eq. 3.6 ff).
fn thesis_axis(k: Axis, p: &[[f64; 3]], q: &[[f64; 2]]) -> (f64, Vec<[f64; 3]>) {
    let n = p.len() as f64;
    let v = penalty_newton(&subproblem(k, p, q));
    let theta = v[1].atan2(v[0]);
    let (c, s) = (theta.cos(), theta.sin());
    let moved = match k {
        Axis::X => {
            let tx = p.iter().zip(q).map(|(a, b)| b[0] - a[0]).sum::<f64>() / n;
            p.iter()
                .map(|&[x, y, z]| [x + tx, c * y - s * z, s * y + c * z + v[2]])
                .collect()
        }
        Axis::Y => p
            .iter()
            .map(|&[x, y, z]| [c * x + s * z + v[2], y, -s * x + c * z + v[3]])
            .collect(),
        Axis::Z => {
            let tz = p.iter().zip(q).map(|(a, b)| b[1] - a[2]).sum::<f64>() / n;
            p.iter()
                .map(|&[x, y, z]| [c * x - s * y + v[2], s * x + c * y, z + tz])
                .collect()
        }
    };
    (theta, moved)
}

/// The scale of eq. 3.5: `s* = Σ a_ij b_ij / Σ a_ij²` over all pairs i < j,
/// with `a` the squared 3D and `b` the squared 2D distances.
fn thesis_scale(p: &[[f64; 3]], q: &[[f64; 2]]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            let a: f64 = (0..3).map(|d| (p[i][d] - p[j][d]).powi(2)).sum();
            let b: f64 = (0..2).map(|d| (q[i][d] - q[j][d]).powi(2)).sum();
            num += a * b;
            den += a * a;
        }
    }
    num / den
}

/// The thesis pipeline `M_x(M_y(M_z(v)))`: the points scaled by `scale`
/// (eq. 3.5 unless given), then the Z, Y and X fits in turn, each on the
/// previous one's output. The thesis leaves open how the three per-axis
/// scales relate; the scale is applied once, in `M_z`, with `s_y = s_x = 1`
/// (repeating eq. 3.5 on scaled points would undo it). Returns the moved
/// points.
fn thesis_pipeline(pairs: &[Pair], scale: Option<f64>) -> Vec<[f64; 3]> {
    let p: Vec<[f64; 3]> = pairs.iter().map(|p| p.template).collect();
    let q: Vec<[f64; 2]> = pairs.iter().map(|p| p.sketch).collect();
    let s = scale.unwrap_or_else(|| thesis_scale(&p, &q));
    let mut v: Vec<[f64; 3]> = p.iter().map(|a| [s * a[0], s * a[1], s * a[2]]).collect();
    for k in [Axis::Z, Axis::Y, Axis::X] {
        v = thesis_axis(k, &v, &q).1;
    }
    v
}

/// §6.3 closed forms of the single-axis fits, on scaled points: in-plane
/// (about Y) `θ = atan2(b, a)` with `a = Σ (x̃ x̃' + z̃ z̃')`,
/// `b = Σ (z̃ x̃' − x̃ z̃')`; out of plane, `min |C a + S b − c|²` on the unit
/// circle over 720 samples of θ, polished by Newton's method on θ.
fn closed_form(k: Axis, p: &[[f64; 3]], q: &[[f64; 2]]) -> f64 {
    let n = p.len() as f64;
    let centre = |f: &dyn Fn(usize) -> f64| -> Vec<f64> {
        let v: Vec<f64> = (0..p.len()).map(f).collect();
        let m = v.iter().sum::<f64>() / n;
        v.into_iter().map(|x| x - m).collect()
    };
    let (x, y, z) = (
        centre(&|i| p[i][0]),
        centre(&|i| p[i][1]),
        centre(&|i| p[i][2]),
    );
    let (xq, zq) = (centre(&|i| q[i][0]), centre(&|i| q[i][1]));
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(u, v)| u * v).sum::<f64>();
    let (a, b, c): (Vec<f64>, Vec<f64>, Vec<f64>) = match k {
        Axis::Y => {
            let a = dot(&x, &xq) + dot(&z, &zq);
            let b = dot(&z, &xq) - dot(&x, &zq);
            return b.atan2(a);
        }
        Axis::X => (z, y, zq),
        Axis::Z => (x, y.iter().map(|v| -v).collect(), xq),
    };
    let f = |t: f64| -> f64 {
        (0..a.len())
            .map(|i| (t.cos() * a[i] + t.sin() * b[i] - c[i]).powi(2))
            .sum()
    };
    let mut t = (0..720)
        .map(|j| -std::f64::consts::PI + j as f64 * std::f64::consts::PI / 360.0)
        .min_by(|u, v| f(*u).total_cmp(&f(*v)))
        .unwrap();
    for _ in 0..30 {
        let (cs, sn) = (t.cos(), t.sin());
        let (mut d1, mut d2) = (0.0, 0.0);
        for i in 0..a.len() {
            let r = cs * a[i] + sn * b[i] - c[i];
            let dr = -sn * a[i] + cs * b[i];
            let ddr = -cs * a[i] - sn * b[i];
            d1 += 2.0 * r * dr;
            d2 += 2.0 * (dr * dr + r * ddr);
        }
        if d2 <= 0.0 {
            break;
        }
        t -= d1 / d2;
    }
    t
}

// ---------------------------------------------------------------------------
// §6 tests.

#[test]
fn single_axis_thesis_solver_closed_forms_and_joint_solver_agree() {
    let mut rng = Rng(0x5eed_0001);
    let x = rng.points(10);
    let s0 = 1.4;
    for (k, theta0) in [
        (Axis::X, -0.6),
        (Axis::Y, 0.8),
        (Axis::Z, 0.45),
        (Axis::X, 1.1),
    ] {
        let truth = Similarity {
            scale: s0,
            rotation: axis_rotation(k, theta0),
            translation: Vector3::new(0.3, 0.2, -0.7),
        };
        let pairs = pairs_of(&truth, &x, 0.0, &mut rng);
        let scaled: Vec<[f64; 3]> = x
            .iter()
            .map(|a| [s0 * a[0], s0 * a[1], s0 * a[2]])
            .collect();
        let q: Vec<[f64; 2]> = pairs.iter().map(|p| p.sketch).collect();
        let (thesis, moved) = thesis_axis(k, &scaled, &q);
        let closed = closed_form(k, &scaled, &q);
        assert!((thesis - theta0).abs() < 1e-6, "{k:?}: thesis {thesis}");
        assert!((closed - theta0).abs() < 1e-6, "{k:?}: closed {closed}");
        assert!(residual(&moved, &pairs) < 1e-6, "{k:?}");
        let a = joint(&pairs);
        assert!((a.similarity.scale - s0).abs() < 1e-6);
        let r = a.similarity.rotation;
        assert!((r - axis_rotation(k, thesis)).amax() < 1e-6, "{k:?}");
        assert!((r - axis_rotation(k, closed)).amax() < 1e-6, "{k:?}");

        // With noise the single-axis optimum is no longer the truth, but the
        // thesis' penalty-Newton and the closed form still find the same one.
        let noisy = pairs_of(&truth, &x, 0.05, &mut rng);
        let q: Vec<[f64; 2]> = noisy.iter().map(|p| p.sketch).collect();
        let (thesis, _) = thesis_axis(k, &scaled, &q);
        let closed = closed_form(k, &scaled, &q);
        assert!(
            (thesis - closed).abs() < 1e-6,
            "{k:?}: {thesis} vs {closed}"
        );
        assert!(
            (thesis - theta0).abs() > 1e-6,
            "{k:?}: noise changes the optimum"
        );
    }
}

#[test]
fn joint_solver_beats_the_thesis_pipeline_on_general_rotations() {
    let mut rng = Rng(0x5eed_0002);
    for case in 0..8 {
        let x = rng.points(10);
        let s0 = rng.range(0.5, 2.0);
        let truth = Similarity {
            scale: s0,
            rotation: rng.rotation(),
            translation: Vector3::new(rng.normal(), rng.normal(), rng.normal()),
        };
        let pairs = pairs_of(&truth, &x, 0.0, &mut rng);
        let a = joint(&pairs);
        let ours = joint_residual(&a, &pairs);
        let thesis = residual(&thesis_pipeline(&pairs, None), &pairs);
        let thesis_true_scale = residual(&thesis_pipeline(&pairs, Some(s0)), &pairs);
        assert!(ours <= thesis + 1e-9, "case {case}: {ours} vs {thesis}");
        assert!(ours <= thesis_true_scale + 1e-9, "case {case}");
        // Only the joint solver is exact, even when the thesis is handed the
        // true scale.
        assert!(ours < 1e-10, "case {case}: {ours}");
        assert!(
            (a.similarity.rotation - truth.rotation).amax() < 1e-10,
            "case {case}"
        );
        assert!((a.similarity.scale - s0).abs() < 1e-10, "case {case}");
        assert!(thesis > 1e-3 && thesis_true_scale > 1e-3, "case {case}");
    }
}

#[test]
fn thesis_scale_is_not_the_true_scale() {
    let mut rng = Rng(0x5eed_0003);
    for s0 in [0.5, 1.0, 3.0] {
        let x = rng.points(6);
        let truth = Similarity {
            scale: s0,
            rotation: rng.rotation(),
            translation: Vector3::zeros(),
        };
        let pairs = pairs_of(&truth, &x, 0.0, &mut rng);
        let q: Vec<[f64; 2]> = pairs.iter().map(|p| p.sketch).collect();
        let star = thesis_scale(&x, &q);
        // Eq. 3.5 fits squared distances, so s* estimates s0² times a
        // foreshortening factor: projected distances never exceed s0 times
        // the 3D ones, so s* ≤ s0², and even √s* falls short of s0.
        assert!((star - s0).abs() / s0 > 0.1, "s0 {s0}: s* {star}");
        assert!(star < s0 * s0 && star.sqrt() < s0, "s0 {s0}: s* {star}");
        assert!((joint(&pairs).similarity.scale - s0).abs() < 1e-10);
    }
}

#[test]
fn noise_of_one_percent_gives_small_pose_errors_and_rms_near_sigma() {
    let mut rng = Rng(0x5eed_0004);
    let x = rng.points(40);
    let c = centroid(&x);
    let spread = (x
        .iter()
        .map(|p| (0..3).map(|d| (p[d] - c[d]).powi(2)).sum::<f64>())
        .sum::<f64>()
        / (3.0 * x.len() as f64))
        .sqrt();
    let sigma = 0.01 * spread;
    let truth = Similarity {
        scale: 1.7,
        rotation: *Rotation3::new(Vector3::new(0.7, 0.3, -0.9)).matrix(),
        translation: Vector3::new(0.5, 0.1, -2.0),
    };
    let pairs = pairs_of(&truth, &x, sigma, &mut rng);
    let a = joint(&pairs);
    let s = a.similarity;
    assert!(angle_deg(&s.rotation, &truth.rotation) < 2.0);
    assert!((s.scale - 1.7).abs() / 1.7 < 0.01);
    // 80 residuals, 6 pose parameters: E[rms²] = σ² (80 − 6)/80.
    assert!(
        a.rms > 0.7 * sigma && a.rms < 1.3 * sigma,
        "{} vs {sigma}",
        a.rms
    );
    assert!(!a.coplanar);
}

#[test]
fn permuting_or_duplicating_correspondences_is_weighting() {
    let mut rng = Rng(0x5eed_0005);
    let x = rng.points(12);
    let truth = Similarity {
        scale: 0.8,
        rotation: rng.rotation(),
        translation: Vector3::new(0.2, -0.4, 1.0),
    };
    let pairs = pairs_of(&truth, &x, 0.03, &mut rng);
    let base = joint(&pairs).similarity;
    let same = |a: &Similarity, b: &Similarity| {
        (a.scale - b.scale).abs() < 1e-9
            && (a.rotation - b.rotation).amax() < 1e-9
            && (a.translation - b.translation).amax() < 1e-9
    };

    let mut permuted = pairs.clone();
    permuted.reverse();
    permuted.rotate_left(5);
    assert!(same(&joint(&permuted).similarity, &base));

    let mut duplicated = pairs.clone();
    duplicated.push(pairs[3]);
    let mut weighted = pairs.clone();
    weighted[3].weight = 2.0;
    // The same depth point for both (the duplicate would move a centroid).
    let c = centroid(&x);
    let d = align(&duplicated, &xz(), c).unwrap().similarity;
    let w = align(&weighted, &xz(), c).unwrap().similarity;
    assert!(same(&d, &w));
    // And the extra weight matters: it is not the unweighted fit.
    assert!(!same(&d, &base));
}

#[test]
fn coplanar_noisy_input_is_flagged_without_panic() {
    let mut rng = Rng(0x5eed_0006);
    let x: Vec<[f64; 3]> = rng
        .points(15)
        .into_iter()
        .map(|p| [p[0], p[1], 0.3 * p[0] + 0.6 * p[1] + 0.5])
        .collect();
    let truth = Similarity {
        scale: 1.2,
        rotation: *Rotation3::new(Vector3::new(0.1, -0.2, 0.15)).matrix(),
        translation: Vector3::new(0.0, 1.0, 0.0),
    };
    let pairs = pairs_of(&truth, &x, 0.01, &mut rng);
    let a = joint(&pairs);
    assert!(a.coplanar);
    assert!(a.matrix().iter().all(|v| v.is_finite()));
    assert!(a.rms < 0.03, "{}", a.rms);
    assert!((a.similarity.rotation.determinant() - 1.0).abs() < 1e-12);
}
