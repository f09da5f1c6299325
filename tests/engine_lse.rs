//! Laplacian surface editing (Sorkine et al. 2004) against the invariance
//! matrix of docs/algorithms.md §3 and §13: rest, translation, uniform scale and
//! linearised similarity are exact, rotations are O(θ²), the normal matrix is
//! symmetric and coupled, the factorization is reused. Reference figures come
//! from the numpy oracle `tests/oracle/numpy/t2_lse.py` on the same strip.

use std::sync::Arc;

use deformd::deform::lse::Lse;
use deformd::deform::{
    Constraints, DeformError, Deformer, Layout, Method, Params, PreparedMethod, Projection,
    SolverError, Weight, Weights,
};
use deformd::mesh::{Topology, TriMesh};
use nalgebra::{Matrix3, Rotation3, Vector3};

mod oracle;
use oracle::{diag, grid, max_err};

/// The LSE strip of t2_lse.py (85 vertices) and its handles: both ends.
fn strip() -> (TriMesh, Vec<usize>) {
    let m = grid(16, 4, 8.0, 2.0, 0.15);
    let h = (0..m.positions.len())
        .filter(|&i| m.positions[i][0] < 0.6 || m.positions[i][0] > 7.4)
        .collect();
    (m, h)
}

fn map(m: &Matrix3<f64>, t: [f64; 3], p: [f64; 3]) -> [f64; 3] {
    let v = m * Vector3::new(p[0], p[1], p[2]);
    [v[0] + t[0], v[1] + t[1], v[2] + t[2]]
}

/// Solve LSE (uniform weights, as the oracle) with the handles moved by `f`.
fn solve(
    lse: &mut Lse,
    m: &TriMesh,
    topo: &Topology,
    handles: &[usize],
    f: &dyn Fn([f64; 3]) -> [f64; 3],
    weight: Option<f64>,
) -> (Vec<[f64; 3]>, f64, bool) {
    let c = Constraints {
        handles: handles
            .iter()
            .map(|&i| (i as u32, f(m.positions[i])))
            .collect(),
        handle_weight: weight.map(|w| Weight::new(w).unwrap()),
        ..Default::default()
    };
    let layout = Layout::resolve(&m.positions, topo, &c).unwrap();
    let refactorized = lse.prepare(&layout).unwrap();
    let s = lse.solve(&layout, &m.positions, 1, 0.0).unwrap();
    assert_eq!(s.iterations, 1);
    (s.positions, s.energy.unwrap(), refactorized)
}

fn setup(weights: Weights) -> (TriMesh, Vec<usize>, Topology, Lse) {
    let (m, h) = strip();
    let topo = Topology::build(&m);
    let lse = Lse::new(&m, &topo, weights);
    (m, h, topo, lse)
}

#[test]
fn zero_displacement_is_rest() {
    for w in [Weights::Uniform, Weights::Cotangent] {
        let (m, h, topo, mut lse) = setup(w);
        let (x, e, _) = solve(&mut lse, &m, &topo, &h, &|p| p, None);
        assert!(max_err(&x, &m.positions) < 1e-10, "{w:?}");
        assert!(e < 1e-20, "{w:?}: energy {e}");
    }
}

#[test]
fn translation_is_exact_hard_and_soft() {
    let t = [1.0, -2.0, 0.5];
    let f = |p: [f64; 3]| [p[0] + t[0], p[1] + t[1], p[2] + t[2]];
    for w in [Weights::Uniform, Weights::Cotangent] {
        let (m, h, topo, mut lse) = setup(w);
        let moved: Vec<[f64; 3]> = m.positions.iter().map(|&p| f(p)).collect();
        for weight in [None, Some(1.0)] {
            let (x, e, _) = solve(&mut lse, &m, &topo, &h, &f, weight);
            let err = max_err(&x, &moved);
            assert!(err < 1e-9 * diag(&m.positions), "{w:?} {weight:?}: {err}");
            assert!(e < 1e-18, "{w:?} {weight:?}: energy {e}");
        }
    }
}

#[test]
fn uniform_scale_is_exact() {
    for w in [Weights::Uniform, Weights::Cotangent] {
        let (m, h, topo, mut lse) = setup(w);
        let n = m.positions.len() as f64;
        let mut c = [0.0; 3];
        for p in &m.positions {
            for d in 0..3 {
                c[d] += p[d] / n;
            }
        }
        let s = 1.5;
        let f = |p: [f64; 3]| [0, 1, 2].map(|d| c[d] + s * (p[d] - c[d]));
        let scaled: Vec<[f64; 3]> = m.positions.iter().map(|&p| f(p)).collect();
        let (x, _, _) = solve(&mut lse, &m, &topo, &h, &f, None);
        let err = max_err(&x, &scaled);
        // t2_lse.py: 9.9e-14 (the naive Laplacian misses by 0.64).
        assert!(err < 1e-9 * diag(&scaled), "{w:?}: {err}");
    }
}

#[test]
fn linearised_similarity_is_exact() {
    let h = Vector3::new(0.05, -0.1, 0.2);
    let ms = Matrix3::identity() * 1.2 + h.cross_matrix();
    for w in [Weights::Uniform, Weights::Cotangent] {
        let (m, hs, topo, mut lse) = setup(w);
        let f = |p: [f64; 3]| map(&ms, [0.0; 3], p);
        let target: Vec<[f64; 3]> = m.positions.iter().map(|&p| f(p)).collect();
        let (x, e, _) = solve(&mut lse, &m, &topo, &hs, &f, None);
        let err = max_err(&x, &target);
        // t2_lse.py: 1.5e-13 (naive: 0.40).
        assert!(err < 1e-9 * diag(&target), "{w:?}: {err}");
        assert!(e < 1e-18, "{w:?}: energy {e}");
    }
}

#[test]
fn rotation_error_is_second_order() {
    let (m, h, topo, mut lse) = setup(Weights::Uniform);
    let err = |lse: &mut Lse, a: f64| {
        let r = *Rotation3::from_axis_angle(&Vector3::z_axis(), a).matrix();
        let f = |p: [f64; 3]| map(&r, [0.0; 3], p);
        let target: Vec<[f64; 3]> = m.positions.iter().map(|&p| f(p)).collect();
        let (x, _, _) = solve(lse, &m, &topo, &h, &f, None);
        max_err(&x, &target)
    };
    let e05 = err(&mut lse, 0.05);
    let e20 = err(&mut lse, 0.2);
    let ratio = e20 / e05;
    assert!(
        (10.0..=22.0).contains(&ratio),
        "error ratio {ratio} ({e05}, {e20})"
    );
    assert!(e05 < 1e-3 * diag(&m.positions), "{e05}");
    // t2_lse.py: 3.701e-4 at 0.05 rad and 5.902e-3 at 0.2 rad.
    assert!((e05 - 3.701e-4).abs() < 1e-6, "{e05}");
    assert!((e20 - 5.902e-3).abs() < 1e-5, "{e20}");
}

#[test]
fn normal_matrix_is_symmetric_and_coupled() {
    let (m, _, _, lse) = setup(Weights::Uniform);
    let n = m.positions.len();
    let q = lse.normal_matrix().unwrap();
    assert_eq!(q.nrows(), 3 * n);
    assert_eq!(q.ncols(), 3 * n);
    let mut dense = vec![0.0; 9 * n * n];
    for c in 0..3 * n {
        for (&r, &v) in q.row_idx_of_col_raw(c).iter().zip(q.val_of_col(c)) {
            dense[r * 3 * n + c] += v;
        }
    }
    let mut asym: f64 = 0.0;
    let mut scale: f64 = 0.0;
    for r in 0..3 * n {
        for c in 0..3 * n {
            asym = asym.max((dense[r * 3 * n + c] - dense[c * 3 * n + r]).abs());
            scale = scale.max(dense[r * 3 * n + c].abs());
        }
    }
    assert!(asym <= 1e-12 * scale, "asymmetry {asym}");
    let block_nnz = |bi: usize, bj: usize| {
        (0..n)
            .flat_map(|r| (0..n).map(move |c| (r, c)))
            .filter(|&(r, c)| dense[(bi * n + r) * 3 * n + bj * n + c].abs() > 1e-14 * scale)
            .count()
    };
    for (bi, bj) in [(0, 1), (0, 2), (1, 2)] {
        let k = block_nnz(bi, bj);
        assert!(k > n, "block ({bi},{bj}) has only {k} non-zeros");
    }
}

#[test]
fn factorization_is_reused_for_new_targets() {
    let (m, h, topo, mut lse) = setup(Weights::Uniform);
    let first = |p: [f64; 3]| [p[0], p[1] + 0.3, p[2] - 0.1];
    let r = *Rotation3::from_axis_angle(&Vector3::y_axis(), 0.4).matrix();
    let second = |p: [f64; 3]| map(&r, [0.1, 0.0, 0.2], p);
    let (_, _, r1) = solve(&mut lse, &m, &topo, &h, &first, None);
    assert!(r1);
    let (x2, _, r2) = solve(&mut lse, &m, &topo, &h, &second, None);
    assert!(!r2, "same handle set: no refactorization");
    let mut fresh = Lse::new(&m, &topo, Weights::Uniform);
    let (xf, _, rf) = solve(&mut fresh, &m, &topo, &h, &second, None);
    assert!(rf);
    assert!(max_err(&x2, &xf) < 1e-12);

    // Soft weights: a new weight refactorizes (same symbolic), a repeat does not.
    let (xs1, _, a) = solve(&mut lse, &m, &topo, &h, &second, Some(1e3));
    let (_, _, b) = solve(&mut lse, &m, &topo, &h, &second, Some(1e3));
    assert!(a && !b);
    let (xs2, _, _) = solve(&mut lse, &m, &topo, &h, &second, Some(1e6));
    let d1 = max_err(&xs1, &x2);
    let d2 = max_err(&xs2, &x2);
    assert!(d2 < d1 / 100.0 && d2 < 1e-4, "soft -> hard: {d1} {d2}");
}

#[test]
fn deformer_facade_runs_lse() {
    let (m, h) = strip();
    let topo = Arc::new(Topology::build(&m));
    let params = Params {
        method: Method::Lse,
        weights: Weights::Cotangent,
        iterations: 1,
        tolerance: 0.0,
    };
    let mut d = Deformer::new(Arc::new(m.clone()), topo, params);
    let c = Constraints {
        handles: h
            .iter()
            .map(|&i| {
                let p = m.positions[i];
                (i as u32, [p[0], p[1], p[2] + 0.5 * (p[0] / 8.0)])
            })
            .collect(),
        ..Default::default()
    };
    let out = d.deform(&c).unwrap();
    assert!(out.refactorized);
    assert!(out.max_constraint_error < 1e-12);
    assert!(d.factor_len() > 0 && d.factor_bytes() > 0);
    let again = d.deform(&c).unwrap();
    assert!(!again.refactorized);
    assert!(max_err(&again.solution.positions, &out.solution.positions) < 1e-12);
}

/// Sketch points in the view with rows `axes` (origin 0) at the projections
/// of the rest positions of `vertices` moved by (0.2, −0.1, 0.3).
fn sketch_constraints(m: &TriMesh, axes: Matrix3<f64>, vertices: &[usize]) -> Constraints {
    let w = Weight::new(1.0).unwrap();
    Constraints {
        projection: Some(Projection {
            axes: [0, 1, 2].map(|r| [axes[(r, 0)], axes[(r, 1)], axes[(r, 2)]]),
            origin: [0.0; 3],
            points: vertices
                .iter()
                .map(|&v| {
                    let c = axes * (Vector3::from(m.positions[v]) + Vector3::new(0.2, -0.1, 0.3));
                    (v as u32, [c.x, c.y], w)
                })
                .collect(),
        }),
        ..Default::default()
    }
}

// An oblique view is refused before the prepared system changes: the layout
// prepared before still solves, as before.
#[test]
fn a_refused_view_leaves_the_prepared_system_usable() {
    let (m, _) = strip();
    let topo = Arc::new(Topology::build(&m));
    let params = Params {
        method: Method::Lse,
        weights: Weights::Cotangent,
        iterations: 1,
        tolerance: 0.0,
    };
    let mut d = Deformer::new(Arc::new(m.clone()), topo, params);
    let vertices: Vec<usize> = (0..m.positions.len()).step_by(2).collect();
    let xz = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
    let oblique = Rotation3::from_euler_angles(0.3, -0.7, 1.1).into_inner();
    let plane = sketch_constraints(&m, xz, &vertices);
    let first = d.deform(&plane).unwrap();
    let refused = d.deform(&sketch_constraints(&m, oblique, &vertices));
    assert!(
        matches!(
            refused,
            Err(DeformError::Solver(SolverError::Unsupported(_)))
        ),
        "{refused:?}"
    );
    // From the same start (the depth gauge holds the start's depth).
    d.reset();
    let again = d.deform(&plane).unwrap();
    assert!(!again.refactorized);
    assert_eq!(again.solution.positions, first.solution.positions);
}
