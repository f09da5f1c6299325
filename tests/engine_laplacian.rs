//! Naive Laplacian editing (docs/algorithms.md §2) through the `Deformer` facade:
//! known answers on the bumpy strip of `tests/oracle/numpy/t2_lse.py`
//! (its numpy oracle's figures are asserted), invariants (rest, translation),
//! the negative tests (scale, rotation), soft→hard convergence, the
//! factorize-once contract and the singular-component policy, plus the
//! bar test mesh (tests/data/meshes/bar.obj).

use std::sync::Arc;

use deformd::deform::laplacian::Laplacian;
use deformd::deform::{
    ConstraintError, ConstraintPart, Constraints, DeformError, Deformer, FreeParts, Layout, Method,
    Params, PreparedMethod, Weight, Weights,
};
use deformd::mesh::{Topology, TriMesh};

mod common;
mod oracle;

use common::data_path;

/// `grid(16, 4, 8.0, 2.0, 0.15)` of `tests/oracle/numpy/mesh.py`: a 17×5 vertex
/// strip on [0,8]×[0,2].
fn strip() -> TriMesh {
    oracle::grid(16, 4, 8.0, 2.0, 0.15)
}

/// The oracle's handles: x < 0.6 (two left columns) and x > 7.4 (two right ones).
fn strip_handles(mesh: &TriMesh) -> Vec<u32> {
    (0..mesh.positions.len() as u32)
        .filter(|&v| {
            let x = mesh.positions[v as usize][0];
            !(0.6..=7.4).contains(&x)
        })
        .collect()
}

fn deformer(mesh: &TriMesh, weights: Weights) -> Deformer {
    let topo = Topology::build(mesh);
    Deformer::new(
        Arc::new(mesh.clone()),
        Arc::new(topo),
        Params {
            method: Method::Laplacian,
            weights,
            ..Params::default()
        },
    )
}

fn handles_to(
    vs: &[u32],
    f: impl Fn([f64; 3]) -> [f64; 3],
    mesh: &TriMesh,
) -> Vec<(u32, [f64; 3])> {
    vs.iter()
        .map(|&v| (v, f(mesh.positions[v as usize])))
        .collect()
}

fn hard(handles: Vec<(u32, [f64; 3])>) -> Constraints {
    Constraints {
        handles,
        ..Constraints::default()
    }
}

fn soft(handles: Vec<(u32, [f64; 3])>, w: f64) -> Constraints {
    Constraints {
        handles,
        handle_weight: Some(Weight::new(w).unwrap()),
        ..Constraints::default()
    }
}

/// Largest absolute coordinate difference (the oracle's `err`).
fn max_abs(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(p, q)| (0..3).map(move |d| (p[d] - q[d]).abs()))
        .fold(0.0, f64::max)
}

fn map(mesh: &TriMesh, f: impl Fn([f64; 3]) -> [f64; 3]) -> Vec<[f64; 3]> {
    mesh.positions.iter().map(|&p| f(p)).collect()
}

fn rot_z(a: f64) -> impl Fn([f64; 3]) -> [f64; 3] {
    move |p| {
        let (s, c) = a.sin_cos();
        [c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]]
    }
}

fn all_finite(p: &[[f64; 3]]) -> bool {
    p.iter().flatten().all(|x| x.is_finite())
}

#[test]
fn zero_displacement_gives_rest() {
    let mesh = strip();
    let h = strip_handles(&mesh);
    for weights in [Weights::Uniform, Weights::Cotangent] {
        let mut d = deformer(&mesh, weights);
        let out = d.deform(&hard(handles_to(&h, |p| p, &mesh))).unwrap();
        assert!(max_abs(&out.solution.positions, &mesh.positions) < 1e-10);
        assert!(out.solution.energy.unwrap() < 1e-18);
        let out = d.deform(&soft(handles_to(&h, |p| p, &mesh), 2.0)).unwrap();
        assert!(max_abs(&out.solution.positions, &mesh.positions) < 1e-10);
    }
}

#[test]
fn translation_is_exact_hard_and_soft() {
    let mesh = strip();
    let h = strip_handles(&mesh);
    let t = [0.3, -1.2, 0.7];
    let moved = |p: [f64; 3]| [p[0] + t[0], p[1] + t[1], p[2] + t[2]];
    let want = map(&mesh, moved);
    for weights in [Weights::Uniform, Weights::Cotangent] {
        let mut d = deformer(&mesh, weights);
        let out = d.deform(&hard(handles_to(&h, moved, &mesh))).unwrap();
        assert!(max_abs(&out.solution.positions, &want) < 1e-10);
        assert_eq!(out.max_constraint_error, 0.0);
        for w in [0.1, 1.0, 1e4] {
            let out = d.deform(&soft(handles_to(&h, moved, &mesh), w)).unwrap();
            assert!(max_abs(&out.solution.positions, &want) < 1e-10, "w = {w}");
        }
    }
}

#[test]
fn uniform_scale_is_not_reproduced() {
    let mesh = strip();
    let h = strip_handles(&mesh);
    let n = mesh.positions.len() as f64;
    let mut c = [0.0; 3];
    for p in &mesh.positions {
        for d in 0..3 {
            c[d] += p[d] / n;
        }
    }
    let s = 1.5;
    let scale = move |p: [f64; 3]| {
        [
            c[0] + s * (p[0] - c[0]),
            c[1] + s * (p[1] - c[1]),
            c[2] + s * (p[2] - c[2]),
        ]
    };
    let want = map(&mesh, scale);
    let width = 2.0;
    let mut d = deformer(&mesh, Weights::Uniform);
    let got = d.deform(&hard(handles_to(&h, scale, &mesh))).unwrap();
    let e = max_abs(&got.solution.positions, &want);
    // numpy oracle (t2_lse.py, uniform L, hard handles): 0.638978859029953.
    assert!((e - 0.638978859029953).abs() < 1e-9, "{e}");
    assert!(e > 0.1 * width);
    let mut d = deformer(&mesh, Weights::Cotangent);
    let got = d.deform(&hard(handles_to(&h, scale, &mesh))).unwrap();
    assert!(max_abs(&got.solution.positions, &want) > 0.1 * width);
}

#[test]
fn rotation_is_not_reproduced_and_error_grows_with_angle() {
    let mesh = strip();
    let h = strip_handles(&mesh);
    // numpy oracle (t2_lse.py, uniform L, hard handles), printed to 4 digits.
    let oracle = [
        (0.05, 6.467e-2),
        (0.2, 2.666e-1),
        (0.5, 6.909e-1),
        (1.0, 1.369),
        (std::f64::consts::FRAC_PI_2, 1.917),
    ];
    for weights in [Weights::Uniform, Weights::Cotangent] {
        let mut d = deformer(&mesh, weights);
        let mut last = 0.0;
        for &(a, want) in &oracle {
            let out = d.deform(&hard(handles_to(&h, rot_z(a), &mesh))).unwrap();
            assert!(
                !out.refactorized || a == 0.05,
                "one factorization per handle set"
            );
            let e = max_abs(&out.solution.positions, &map(&mesh, rot_z(a)));
            assert!(
                e > last * 1.1,
                "{weights:?}: error must grow: {last} -> {e} at {a}"
            );
            assert!(e > 0.01, "rotation {a} reproduced?");
            if weights == Weights::Uniform {
                assert!((e - want).abs() < 1e-3 * want, "{a}: {e} vs oracle {want}");
            }
            last = e;
        }
    }
}

#[test]
fn soft_handles_converge_to_hard_as_weight_grows() {
    let mesh = strip();
    let h = strip_handles(&mesh);
    let targets = handles_to(&h, rot_z(0.5), &mesh);
    for weights in [Weights::Uniform, Weights::Cotangent] {
        let mut d = deformer(&mesh, weights);
        let x_hard = d.deform(&hard(targets.clone())).unwrap().solution.positions;
        let errs: Vec<f64> = [1e1, 1e3, 1e5]
            .iter()
            .map(|&w| {
                let out = d.deform(&soft(targets.clone(), w)).unwrap();
                assert!(out.refactorized);
                max_abs(&out.solution.positions, &x_hard)
            })
            .collect();
        // ~1/w: each 100× step in w shrinks the gap by ~100×.
        assert!(errs[0] > 1e-4, "{errs:?}");
        for k in 0..2 {
            let r = errs[k] / errs[k + 1];
            assert!((30.0..300.0).contains(&r), "{weights:?}: {errs:?}");
        }
    }
}

#[test]
fn factorize_once_for_new_targets() {
    let mesh = strip();
    let h = strip_handles(&mesh);
    for weights in [Weights::Uniform, Weights::Cotangent] {
        for c in [
            [
                hard(handles_to(&h, rot_z(0.3), &mesh)),
                hard(handles_to(&h, rot_z(-0.8), &mesh)),
            ],
            [
                soft(handles_to(&h, rot_z(0.3), &mesh), 5.0),
                soft(handles_to(&h, rot_z(-0.8), &mesh), 5.0),
            ],
        ] {
            let mut d = deformer(&mesh, weights);
            let first = d.deform(&c[0]).unwrap();
            assert!(first.refactorized);
            assert!(d.factor_len() > 0);
            let second = d.deform(&c[1]).unwrap();
            assert!(!second.refactorized);
            assert_eq!(second.factorize_s, 0.0);
            let fresh = deformer(&mesh, weights).deform(&c[1]).unwrap();
            assert!(fresh.refactorized);
            assert!(max_abs(&second.solution.positions, &fresh.solution.positions) < 1e-12);
            assert!(max_abs(&second.solution.positions, &first.solution.positions) > 0.1);
        }
    }
}

#[test]
fn changed_soft_weights_refactorize_numerically_only() {
    let mesh = strip();
    let topo = Topology::build(&mesh);
    let h = strip_handles(&mesh);
    let targets = handles_to(&h, rot_z(0.4), &mesh);
    let mut lap = Laplacian::new(&mesh, &topo, Weights::Cotangent);
    let l1 = Layout::resolve(&mesh.positions, &topo, &soft(targets.clone(), 1.0)).unwrap();
    let l2 = Layout::resolve(&mesh.positions, &topo, &soft(targets.clone(), 7.0)).unwrap();
    // A different soft *set* (one handle fewer) with the same (empty) known set.
    let l3 = Layout::resolve(&mesh.positions, &topo, &soft(targets[1..].to_vec(), 7.0)).unwrap();
    assert!(lap.prepare(&l1).unwrap());
    assert!(!lap.prepare(&l1).unwrap());
    let len = lap.factor_len();
    assert!(lap.prepare(&l2).unwrap());
    assert!(lap.prepare(&l3).unwrap());
    assert_eq!(
        lap.symbolic_analyses(),
        1,
        "the symbolic analysis is reused"
    );
    assert_eq!(lap.numeric_factorizations(), 3);
    assert_eq!(lap.factor_len(), len);
    let x3 = lap.solve(&l3, &mesh.positions, 1, 0.0).unwrap();
    let mut fresh = Laplacian::new(&mesh, &topo, Weights::Cotangent);
    fresh.prepare(&l3).unwrap();
    let xf = fresh.solve(&l3, &mesh.positions, 1, 0.0).unwrap();
    assert!(max_abs(&x3.positions, &xf.positions) < 1e-12);
    // A changed known set (hard handles) needs a new analysis.
    let l4 = Layout::resolve(&mesh.positions, &topo, &hard(targets)).unwrap();
    assert!(lap.prepare(&l4).unwrap());
    assert_eq!(lap.symbolic_analyses(), 2);
    // Through the facade: a weight change is reported as a refactorization.
    let mut d = deformer(&mesh, Weights::Uniform);
    assert!(
        d.deform(&soft(handles_to(&h, rot_z(0.4), &mesh), 1.0))
            .unwrap()
            .refactorized
    );
    assert!(
        d.deform(&soft(handles_to(&h, rot_z(0.4), &mesh), 3.0))
            .unwrap()
            .refactorized
    );
}

#[test]
fn unconstrained_component_stays_at_rest() {
    let a = strip();
    let na = a.positions.len() as u32;
    let mut positions = a.positions.clone();
    positions.extend(a.positions.iter().map(|p| [p[0], p[1] + 5.0, p[2] + 1.0]));
    let mut triangles = a.triangles.clone();
    triangles.extend(
        a.triangles
            .iter()
            .map(|t| [t[0] + na, t[1] + na, t[2] + na]),
    );
    let mesh = TriMesh::new(positions, triangles).unwrap();
    let h = strip_handles(&a);
    for weights in [Weights::Uniform, Weights::Cotangent] {
        let mut d = deformer(&mesh, weights);
        // With `rest` (by default it follows, tests/engine_free_parts.rs).
        for c in [
            hard(handles_to(&h, rot_z(0.7), &mesh)),
            soft(handles_to(&h, rot_z(0.7), &mesh), 10.0),
        ] {
            let c = Constraints {
                free_parts: FreeParts::Rest,
                ..c
            };
            let out = d.deform(&c).unwrap();
            let x = &out.solution.positions;
            assert!(all_finite(x));
            assert_eq!(&x[na as usize..], &mesh.positions[na as usize..]);
            assert!(max_abs(&x[..na as usize], &a.positions) > 0.1);
        }
    }
}

#[test]
fn unreferenced_vertex_stays_put() {
    let mut mesh = strip();
    mesh.positions.insert(0, [3.0, -4.0, 2.0]);
    for t in &mut mesh.triangles {
        for v in t.iter_mut() {
            *v += 1;
        }
    }
    let h: Vec<u32> = strip_handles(&strip()).iter().map(|v| v + 1).collect();
    for weights in [Weights::Uniform, Weights::Cotangent] {
        let mut d = deformer(&mesh, weights);
        let t = [0.5, 0.5, 0.5];
        let moved = |p: [f64; 3]| [p[0] + t[0], p[1] + t[1], p[2] + t[2]];
        let out = d.deform(&hard(handles_to(&h, moved, &mesh))).unwrap();
        assert_eq!(out.solution.positions[0], [3.0, -4.0, 2.0]);
        assert!(max_abs(&out.solution.positions[1..], &map(&mesh, moved)[1..]) < 1e-10);
    }
}

#[test]
fn bad_constraints_are_errors_not_nan() {
    let mesh = strip();
    let mut d = deformer(&mesh, Weights::Cotangent);
    let e = d.deform(&hard(vec![(10_000, [0.0; 3])])).unwrap_err();
    assert_eq!(
        e,
        DeformError::Constraint(ConstraintError::IndexOutOfRange {
            part: ConstraintPart::Handle(0),
            index: 10_000,
            count: mesh.positions.len()
        })
    );
    let e = d
        .deform(&hard(vec![(0, [0.0; 3]), (1, [0.0, f64::NAN, 0.0])]))
        .unwrap_err();
    assert_eq!(
        e,
        DeformError::Constraint(ConstraintError::NonFiniteTarget { handle: 1 })
    );
    // A weight that is not a finite number > 0 cannot be expressed.
    for w in [-1.0, 0.0, f64::NAN, f64::INFINITY] {
        assert_eq!(Weight::new(w), None, "{w}");
    }
    // No constraint at all: the only component is held by nothing and stays at rest.
    let out = d.deform(&Constraints::default()).unwrap();
    assert_eq!(out.solution.positions, mesh.positions);
}

#[test]
fn vertex_in_degenerate_faces_only_is_finite() {
    // A vertex on the middle of a strip edge, joined by a zero-area face only:
    // it has no cotangent energy (stays at rest) and a uniform one (moves).
    let mut mesh = strip();
    let (a, b) = (20u32, 21u32);
    let pa = mesh.positions[a as usize];
    let pb = mesh.positions[b as usize];
    let mid = mesh.positions.len() as u32;
    mesh.positions.push([
        0.5 * (pa[0] + pb[0]),
        0.5 * (pa[1] + pb[1]),
        0.5 * (pa[2] + pb[2]),
    ]);
    mesh.triangles.push([a, b, mid]);
    let h = strip_handles(&mesh);
    let t = [0.1, 0.2, 0.3];
    let moved = |p: [f64; 3]| [p[0] + t[0], p[1] + t[1], p[2] + t[2]];
    let mut d = deformer(&mesh, Weights::Cotangent);
    let out = d.deform(&hard(handles_to(&h, moved, &mesh))).unwrap();
    assert!(all_finite(&out.solution.positions));
    assert_eq!(
        out.solution.positions[mid as usize],
        mesh.positions[mid as usize]
    );
    let n = mid as usize;
    assert!(max_abs(&out.solution.positions[..n], &map(&mesh, moved)[..n]) < 1e-10);
    let mut d = deformer(&mesh, Weights::Uniform);
    let out = d.deform(&hard(handles_to(&h, moved, &mesh))).unwrap();
    assert!(max_abs(&out.solution.positions, &map(&mesh, moved)) < 1e-10);
}

/// A test mesh of `tests/data/meshes`, read with the crate's OBJ reader.
fn read_obj(name: &str) -> TriMesh {
    let path = data_path(&format!("meshes/{name}"));
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let s = deformd::mesh::io::obj::read_obj(&bytes).unwrap();
    TriMesh::new(s.positions, s.triangles).unwrap()
}

#[test]
fn bar_scenario_hard_handles() {
    let mesh = read_obj("bar.obj");
    let scen: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data_path("scenarios/bar.json")).unwrap())
            .unwrap();
    assert_eq!(
        mesh.positions.len(),
        scen["n_vertices"].as_u64().unwrap() as usize
    );
    let ids = |k: &str| -> Vec<u32> {
        scen[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u32)
            .collect()
    };
    let (fixed, handles) = (ids("fixed"), ids("handles"));
    let targets = |name: &str| -> Vec<(u32, [f64; 3])> {
        let s = scen["scenarios"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == name)
            .unwrap();
        handles
            .iter()
            .zip(s["handle_targets"].as_array().unwrap())
            .map(|(&v, t)| {
                let t: Vec<f64> = t
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect();
                (v, [t[0], t[1], t[2]])
            })
            .collect()
    };
    let with_anchors = |h: Vec<(u32, [f64; 3])>| Constraints {
        anchors: fixed.clone(),
        handles: h,
        ..Constraints::default()
    };
    for weights in [Weights::Cotangent, Weights::Uniform] {
        let mut d = deformer(&mesh, weights);
        // Targets at rest reproduce the rest mesh.
        let rest = d
            .deform(&with_anchors(handles_to(&handles, |p| p, &mesh)))
            .unwrap();
        assert!(rest.refactorized);
        assert!(max_abs(&rest.solution.positions, &mesh.positions) < 1e-10);
        // The scenarios of tests/data/scenarios share one factorization.
        let tr = d.deform(&with_anchors(targets("translate"))).unwrap();
        let ro = d.deform(&with_anchors(targets("rotate45"))).unwrap();
        assert!(!tr.refactorized && !ro.refactorized);
        for out in [&tr, &ro] {
            assert!(all_finite(&out.solution.positions));
            assert!(out.max_constraint_error < 1e-12);
            assert!(out.solution.energy.unwrap() > 0.0);
        }
        // Fixed vertices exactly at rest; a far-from-constraints vertex moved.
        for &v in &fixed {
            assert_eq!(
                tr.solution.positions[v as usize],
                mesh.positions[v as usize]
            );
        }
        assert!(max_abs(&tr.solution.positions, &mesh.positions) > 0.1);
        // Moving every constrained vertex by one vector translates the bar.
        let t = [0.05, -0.1, 0.2];
        let moved = |p: [f64; 3]| [p[0] + t[0], p[1] + t[1], p[2] + t[2]];
        let all: Vec<u32> = fixed.iter().chain(&handles).copied().collect();
        let out = d.deform(&hard(handles_to(&all, moved, &mesh))).unwrap();
        assert!(max_abs(&out.solution.positions, &map(&mesh, moved)) < 1e-10);
    }
}
