//! ARAP (Sorkine & Alexa 2007) against the invariance matrix of
//! docs/algorithms.md §4 and §13: rest and translation are exact, a rigid motion
//! is a fixed point and is reached from rest, the energy never increases,
//! the factorization is reused, soft tends to hard. (The rotation fitting
//! has its own tests in `mesh::rotation`.)
//! Reference figures come from the numpy oracle
//! `tests/oracle/numpy/t3_arap.py` / `t3b.py` on the same strip.

use std::sync::Arc;

use deformd::deform::arap::Arap;
use deformd::deform::{
    Constraints, Deformer, Layout, Method, Params, PreparedMethod, Solution, Weight, Weights,
};
use deformd::mesh::{Topology, TriMesh};
use nalgebra::{Matrix3, Rotation3, Vector3};

mod oracle;
use oracle::{diag, grid, max_err};

/// The ARAP strip of t3_arap.py (125 vertices) and its handles: both ends.
fn strip() -> (TriMesh, Vec<usize>, Vec<usize>) {
    let m = grid(24, 4, 8.0, 1.5, 0.1);
    let left = (0..m.positions.len())
        .filter(|&i| m.positions[i][0] < 0.4)
        .collect();
    let right = (0..m.positions.len())
        .filter(|&i| m.positions[i][0] > 7.6)
        .collect();
    (m, left, right)
}

fn ry(a: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Vector3::y_axis(), a).matrix()
}

fn apply(m: &Matrix3<f64>, t: [f64; 3], p: [f64; 3]) -> [f64; 3] {
    let v = m * Vector3::new(p[0], p[1], p[2]);
    [v[0] + t[0], v[1] + t[1], v[2] + t[2]]
}

fn handles_to(
    mesh: &TriMesh,
    idx: &[usize],
    f: impl Fn([f64; 3]) -> [f64; 3],
    weight: Option<f64>,
) -> Constraints {
    Constraints {
        handles: idx
            .iter()
            .map(|&i| (i as u32, f(mesh.positions[i])))
            .collect(),
        handle_weight: weight.map(|w| Weight::new(w).unwrap()),
        ..Default::default()
    }
}

fn arap_on(mesh: &TriMesh) -> (Arap, Topology) {
    let topo = Topology::build(mesh);
    (Arap::new(mesh, &topo), topo)
}

/// Prepare (factorizing when the key changed) and run at most `iterations`
/// from `initial`.
fn run(
    arap: &mut Arap,
    layout: &Layout,
    initial: &[[f64; 3]],
    iterations: usize,
    tolerance: f64,
) -> Solution {
    arap.prepare(layout).unwrap();
    arap.solve(layout, initial, iterations, tolerance).unwrap()
}

/// Rest positions with the known vertices on their targets (libigl's initial guess,
/// which the numpy oracle uses).
fn snapped(m: &TriMesh, layout: &Layout) -> Vec<[f64; 3]> {
    let mut pos = m.positions.clone();
    for (p, &v) in layout.known().iter().enumerate() {
        pos[v] = [0, 1, 2].map(|d| layout.known_values()[(p, d)]);
    }
    pos
}

fn both(l: &[usize], r: &[usize]) -> Vec<usize> {
    l.iter().chain(r).copied().collect()
}

#[test]
fn zero_displacement_is_rest_with_zero_energy() {
    let (m, l, r) = strip();
    let (mut arap, topo) = arap_on(&m);
    let layout = Layout::resolve(
        &m.positions,
        &topo,
        &handles_to(&m, &both(&l, &r), |p| p, None),
    )
    .unwrap();
    assert!(arap.prepare(&layout).unwrap());
    let s = arap.solve(&layout, &m.positions, 10, 1e-4).unwrap();
    assert!(max_err(&s.positions, &m.positions) < 1e-10 * diag(&m.positions));
    assert!(s.energy.unwrap() < 1e-20, "energy {:?}", s.energy);
}

#[test]
fn translation_is_exact_hard_and_soft() {
    let (m, l, r) = strip();
    let t = [1.0, -2.0, 0.5];
    let moved: Vec<[f64; 3]> = m
        .positions
        .iter()
        .map(|p| [p[0] + t[0], p[1] + t[1], p[2] + t[2]])
        .collect();
    for weight in [None, Some(10.0)] {
        let (mut arap, topo) = arap_on(&m);
        let c = handles_to(
            &m,
            &both(&l, &r),
            |p| [p[0] + t[0], p[1] + t[1], p[2] + t[2]],
            weight,
        );
        let layout = Layout::resolve(&m.positions, &topo, &c).unwrap();
        let s = run(&mut arap, &layout, &m.positions, 10, 1e-4);
        let e = max_err(&s.positions, &moved);
        assert!(e < 1e-9 * diag(&m.positions), "{weight:?}: error {e}");
        assert!(
            s.energy.unwrap() < 1e-18,
            "{weight:?}: energy {:?}",
            s.energy
        );
    }
}

#[test]
fn rigid_motion_is_a_fixed_point() {
    let (m, l, r) = strip();
    let r0 = ry(0.8);
    let t = [0.3, 1.0, -0.2];
    let rigid: Vec<[f64; 3]> = m.positions.iter().map(|&p| apply(&r0, t, p)).collect();
    let (mut arap, topo) = arap_on(&m);
    let c = handles_to(&m, &both(&l, &r), |p| apply(&r0, t, p), None);
    let layout = Layout::resolve(&m.positions, &topo, &c).unwrap();
    let s = run(&mut arap, &layout, &rigid, 1, 0.0);
    assert_eq!(s.iterations, 1);
    assert!(max_err(&s.positions, &rigid) < 1e-9 * diag(&m.positions));
    assert!(s.energy.unwrap() < 1e-18);
    for (i, ri) in arap.rotations().iter().enumerate() {
        assert!((ri - r0).abs().max() < 1e-9, "R_{i} differs from R0");
    }
}

#[test]
fn rigid_motion_is_reached_from_rest() {
    let (m, l, r) = strip();
    let r0 = ry(0.8);
    let t = [0.3, 1.0, -0.2];
    let rigid: Vec<[f64; 3]> = m.positions.iter().map(|&p| apply(&r0, t, p)).collect();
    let c = handles_to(&m, &both(&l, &r), |p| apply(&r0, t, p), None);
    let mut errors = Vec::new();
    let (mut arap, topo) = arap_on(&m);
    let layout = Layout::resolve(&m.positions, &topo, &c).unwrap();
    for iterations in [1, 20, 60, 200] {
        // One factorization serves every iteration count.
        let s = run(&mut arap, &layout, &m.positions, iterations, 0.0);
        assert_eq!(s.iterations, iterations);
        errors.push(max_err(&s.positions, &rigid));
        if iterations >= 60 {
            // Same algorithm as the numpy oracle (t3b.py), which starts from the
            // snapped rest mesh: 0.037295 after 60 iterations, 0.0048440 after 200.
            let oracle = if iterations == 60 {
                0.037295
            } else {
                0.0048440
            };
            let e = max_err(
                &run(&mut arap, &layout, &snapped(&m, &layout), iterations, 0.0).positions,
                &rigid,
            );
            assert!((e - oracle).abs() < 1e-6, "{iterations}: {e} vs {oracle}");
        }
    }
    assert!(errors.windows(2).all(|w| w[1] < w[0]), "{errors:?}");
    assert!(errors[3] < 1e-2 * diag(&m.positions), "{errors:?}");
    assert_eq!(arap.system().factorizations(), 1);
}

/// The 90° bend of t3_arap.py: left end fixed, right end rotated and moved.
fn bend(m: &TriMesh, l: &[usize], r: &[usize]) -> Constraints {
    let r90 = ry(std::f64::consts::FRAC_PI_2);
    let mut c = [0.0; 3];
    for &i in r {
        for (cd, x) in c.iter_mut().zip(m.positions[i]) {
            *cd += x / r.len() as f64;
        }
    }
    let mut handles: Vec<(u32, [f64; 3])> = l.iter().map(|&i| (i as u32, m.positions[i])).collect();
    for &i in r {
        let p = m.positions[i];
        let q = apply(&r90, [0.0; 3], [p[0] - c[0], p[1] - c[1], p[2] - c[2]]);
        handles.push((
            i as u32,
            [q[0] + c[0] - 2.0, q[1] + c[1], q[2] + c[2] + 2.5],
        ));
    }
    Constraints {
        handles,
        ..Default::default()
    }
}

#[test]
fn energy_never_increases_on_a_bend() {
    let (m, l, r) = strip();
    let (mut arap, topo) = arap_on(&m);
    let layout = Layout::resolve(&m.positions, &topo, &bend(&m, &l, &r)).unwrap();
    arap.prepare(&layout).unwrap();
    // Low-level: record E after every local and every global step, from the
    // rest mesh as `solve` does (the first local step fits the identity).
    let mut pos = m.positions.clone();
    let mut energies = Vec::new();
    for _ in 0..40 {
        arap.local_step(&pos);
        energies.push(arap.energy_with(&pos, arap.rotations()));
        pos = arap.global_step(&layout).unwrap().to_vec();
        energies.push(arap.energy_with(&pos, arap.rotations()));
    }
    assert!(energies[0] < 1e-20, "rest rotations are the identity");
    // From the first global step on (constraints in force) E never increases.
    let e0 = energies[1];
    for k in 2..energies.len() {
        assert!(
            energies[k] <= energies[k - 1] + 1e-12 * e0,
            "step {k}: {} -> {}",
            energies[k - 1],
            energies[k]
        );
    }
    assert!(energies[79] < 0.05 * e0);
    // The packaged solve runs the same iterations; its E_k is the energy after
    // the local step that follows global step k (rotations refitted).
    arap.local_step(&pos);
    energies.push(arap.energy_with(&pos, arap.rotations()));
    assert!(energies[80] <= energies[79] + 1e-12 * e0);
    let s = arap.solve(&layout, &m.positions, 40, 0.0).unwrap();
    let h = arap.energy_history().to_vec();
    assert_eq!(h.len(), 40);
    for k in 0..40 {
        assert!((h[k] - energies[2 * k + 2]).abs() <= 1e-12 * e0);
    }
    assert!((arap.energy(&s.positions) - h[39]).abs() <= 1e-12 * e0);
    assert_eq!(s.energy, h.last().copied());
    assert!(max_err(&s.positions, &pos) < 1e-12);
    // t3_arap.py starts from the snapped rest mesh and reports E after the
    // global step with the rotations of the preceding local step: 0.888799
    // after 40 iterations.
    let mut pos = snapped(&m, &layout);
    for _ in 0..40 {
        arap.local_step(&pos);
        pos = arap.global_step(&layout).unwrap().to_vec();
    }
    let oracle_style = arap.energy_with(&pos, arap.rotations());
    assert!((oracle_style - 0.888799).abs() < 1e-5, "{oracle_style}");
    let s = arap.solve(&layout, &snapped(&m, &layout), 40, 0.0).unwrap();
    let h = arap.energy_history();
    assert!(max_err(&s.positions, &pos) < 1e-12);
    assert!(h[39] <= oracle_style && h[39] > 0.99 * oracle_style);
    assert!(h.windows(2).all(|w| w[1] <= w[0] + 1e-12 * h[0]));
}

#[test]
fn tolerance_stops_early() {
    let (m, l, r) = strip();
    let (mut arap, topo) = arap_on(&m);
    let layout = Layout::resolve(&m.positions, &topo, &bend(&m, &l, &r)).unwrap();
    let s = run(&mut arap, &layout, &m.positions, 500, 1e-3);
    assert!(s.iterations > 1 && s.iterations < 500, "{}", s.iterations);
    let h = arap.energy_history();
    let k = h.len() - 1;
    assert!((h[k] - h[k - 1]).abs() / h[k] < 1e-3);
    assert!((h[k - 1] - h[k - 2]).abs() / h[k - 1] >= 1e-3);
}

#[test]
fn factorization_is_reused_for_new_targets() {
    let (m, l, r) = strip();
    let mesh = Arc::new(m.clone());
    let topo = Arc::new(Topology::build(&m));
    let params = Params {
        method: Method::Arap,
        weights: Weights::Cotangent,
        iterations: 10,
        tolerance: 0.0,
    };
    let a = handles_to(&m, &both(&l, &r), |p| [p[0], p[1] + 0.5, p[2]], None);
    let b = bend(&m, &l, &r);
    let mut first = Deformer::new(mesh.clone(), topo.clone(), params);
    let oa = first.deform(&a).unwrap();
    assert!(oa.refactorized);
    first.reset();
    let ob = first.deform(&b).unwrap();
    assert!(!ob.refactorized, "same handle set: no refactorization");
    let mut fresh = Deformer::new(mesh, topo, params);
    let of = fresh.deform(&b).unwrap();
    assert!(of.refactorized);
    assert!(max_err(&ob.solution.positions, &of.solution.positions) < 1e-12);
    assert!(ob.max_constraint_error < 1e-12);

    // Continuing from the previous answer (the Deformer's default) equals a
    // fresh method object started from that answer.
    let oc = first.deform(&a).unwrap();
    assert!(!oc.refactorized);
    let (mut arap, topo) = arap_on(&m);
    let layout = Layout::resolve(&m.positions, &topo, &a).unwrap();
    let s = run(&mut arap, &layout, &ob.solution.positions, 10, 0.0);
    assert!(max_err(&oc.solution.positions, &s.positions) < 1e-12);
}

#[test]
fn soft_handles_tend_to_hard_ones() {
    let (m, l, r) = strip();
    let (mut arap, topo) = arap_on(&m);
    let hard = Layout::resolve(&m.positions, &topo, &bend(&m, &l, &r)).unwrap();
    let xh = run(&mut arap, &hard, &m.positions, 10, 0.0).positions;
    let mut errors = Vec::new();
    for w in [1e2, 1e4, 1e6] {
        let mut c = bend(&m, &l, &r);
        c.handle_weight = Weight::new(w);
        let soft = Layout::resolve(&m.positions, &topo, &c).unwrap();
        assert!(arap.prepare(&soft).unwrap());
        let xs = arap.solve(&soft, &m.positions, 10, 0.0).unwrap().positions;
        errors.push(max_err(&xs, &xh));
    }
    assert!(errors[0] > errors[1] && errors[1] > errors[2], "{errors:?}");
    assert!(errors[2] < 1e-4 * diag(&m.positions), "{errors:?}");
}

#[test]
fn naive_laplacian_is_not_rigid() {
    let (m, l, r) = strip();
    let r0 = ry(0.8);
    let t = [0.3, 1.0, -0.2];
    let rigid: Vec<[f64; 3]> = m.positions.iter().map(|&p| apply(&r0, t, p)).collect();
    let c = handles_to(&m, &both(&l, &r), |p| apply(&r0, t, p), None);
    let mesh = Arc::new(m.clone());
    let topo = Arc::new(Topology::build(&m));
    let run = |method, weights| {
        let params = Params {
            method,
            weights,
            iterations: 200,
            tolerance: 0.0,
        };
        let mut d = Deformer::new(mesh.clone(), topo.clone(), params);
        max_err(&d.deform(&c).unwrap().solution.positions, &rigid)
    };
    // t3_arap.py: the naive (uniform) Laplacian misses by 0.43 under this
    // motion; its ARAP is the cotangent one.
    let naive = run(Method::Laplacian, Weights::Uniform);
    let arap = run(Method::Arap, Weights::Cotangent);
    assert!(naive > 0.1, "naive error {naive}");
    assert!(arap < naive / 10.0, "arap {arap} vs naive {naive}");
}

/// Uniform weights (w_ij = 1): still exact on translations, still a descent
/// method, and a different energy from the cotangent one on a bend.
#[test]
fn uniform_weights_translate_exactly_and_descend() {
    use deformd::deform::Weights;
    let (m, l, r) = strip();
    let topo = Topology::build(&m);
    let t = [0.3, -0.1, 0.2];
    let c = handles_to(
        &m,
        &both(&l, &r),
        |p| [p[0] + t[0], p[1] + t[1], p[2] + t[2]],
        None,
    );
    let layout = Layout::resolve(&m.positions, &topo, &c).unwrap();
    let mut uni = Arap::with_weights(&m, &topo, Weights::Uniform);
    let s = run(&mut uni, &layout, &m.positions, 10, 0.0);
    let moved: Vec<[f64; 3]> = m
        .positions
        .iter()
        .map(|p| [p[0] + t[0], p[1] + t[1], p[2] + t[2]])
        .collect();
    assert!(max_err(&s.positions, &moved) < 1e-9 * diag(&m.positions));

    let layout = Layout::resolve(&m.positions, &topo, &bend(&m, &l, &r)).unwrap();
    let mut uni = Arap::with_weights(&m, &topo, Weights::Uniform);
    run(&mut uni, &layout, &m.positions, 30, 0.0);
    let h = uni.energy_history().to_vec();
    assert!(h.windows(2).all(|w| w[1] <= w[0] + 1e-12 * h[0]), "{h:?}");
    let mut cot = Arap::with_weights(&m, &topo, Weights::Cotangent);
    let sc = run(&mut cot, &layout, &m.positions, 30, 0.0);
    let su = run(&mut uni, &layout, &m.positions, 30, 0.0);
    assert!(
        max_err(&sc.positions, &su.positions) > 1e-6,
        "the weights must matter"
    );
}
