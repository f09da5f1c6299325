//! The three methods on the real meshes of the reference harness
//! (`../shared/meshes/*.obj`, fixed and handle sets of
//! `../shared/anchors/scenarios/<mesh>.json`): constraints met, finite
//! positions, no flipped triangles for the translation (ARAP and Laplacian),
//! ARAP energy decreasing over the iterations.
//!
//! Bunny (34,834 vertices) runs with the Laplacian and ARAP; its LSE system
//! and the ARAP timing are `#[ignore]`d: `cargo test --release --test
//! engine_meshes -- --ignored --nocapture --test-threads 1`.

use std::sync::Arc;
use std::time::Instant;

use deformd::deform::arap::Arap;
use deformd::deform::{Constraints, Deformer, Layout, Method, Params, PreparedMethod, Weights};
use deformd::mesh::io::obj::read_obj;
use deformd::mesh::{Topology, TriMesh};

struct Case {
    mesh: TriMesh,
    fixed: Vec<u32>,
    handles: Vec<u32>,
    /// (scenario name, handle targets).
    scenarios: Vec<(String, Vec<[f64; 3]>)>,
    diag: f64,
}

fn load(name: &str) -> Case {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared");
    let bytes = std::fs::read(format!("{dir}/meshes/{name}.obj")).unwrap();
    let s = read_obj(&bytes).unwrap();
    let mesh = TriMesh::new(s.positions, s.triangles).unwrap();
    let text = std::fs::read_to_string(format!("{dir}/anchors/scenarios/{name}.json")).unwrap();
    let j: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        j["n_vertices"].as_u64().unwrap() as usize,
        mesh.positions.len()
    );
    assert_eq!(j["index_base"].as_u64(), Some(0));
    let ids = |v: &serde_json::Value| -> Vec<u32> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap() as u32)
            .collect()
    };
    let scenarios = j["scenarios"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            let t = s["handle_targets"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| {
                    let p = p.as_array().unwrap();
                    [0, 1, 2].map(|d| p[d].as_f64().unwrap())
                })
                .collect();
            (s["name"].as_str().unwrap().to_string(), t)
        })
        .collect();
    Case {
        diag: j["bbox_diagonal"].as_f64().unwrap(),
        fixed: ids(&j["fixed"]),
        handles: ids(&j["handles"]),
        scenarios,
        mesh,
    }
}

impl Case {
    fn constraints(&self, scenario: &str) -> Constraints {
        let (_, targets) = self.scenarios.iter().find(|(n, _)| n == scenario).unwrap();
        assert_eq!(targets.len(), self.handles.len());
        Constraints {
            anchors: self.fixed.clone(),
            handles: self
                .handles
                .iter()
                .copied()
                .zip(targets.iter().copied())
                .collect(),
            ..Default::default()
        }
    }
}

fn face_normal(p: &[[f64; 3]], t: [u32; 3]) -> [f64; 3] {
    let (a, b, c) = (p[t[0] as usize], p[t[1] as usize], p[t[2] as usize]);
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

/// Faces with `n_rest · n_def ≤ 0` among the faces of non-zero rest area.
fn flipped(mesh: &TriMesh, def: &[[f64; 3]]) -> usize {
    mesh.triangles
        .iter()
        .filter(|&&t| {
            let a = face_normal(&mesh.positions, t);
            let b = face_normal(def, t);
            let rest_area2 = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
            rest_area2 > 0.0 && a[0] * b[0] + a[1] * b[1] + a[2] * b[2] <= 0.0
        })
        .count()
}

fn params(method: Method) -> Params {
    Params {
        method,
        weights: Weights::Cotangent,
        iterations: 10,
        tolerance: 0.0,
    }
}

fn check_mesh(name: &str, methods: &[Method]) {
    let case = load(name);
    let mesh = Arc::new(case.mesh.clone());
    let topo = Arc::new(Topology::build(&case.mesh));
    for &method in methods {
        for scenario in ["translate", "rotate45"] {
            let c = case.constraints(scenario);
            let mut d = Deformer::new(mesh.clone(), topo.clone(), params(method));
            let out = d.deform(&c).unwrap();
            let p = &out.solution.positions;
            assert!(
                out.max_constraint_error <= 1e-9 * case.diag,
                "{name} {scenario} {method:?}: constraint error {}",
                out.max_constraint_error
            );
            assert!(p.iter().all(|q| q.iter().all(|x| x.is_finite())));
            let moved = p
                .iter()
                .zip(&case.mesh.positions)
                .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max))
                .fold(0.0, f64::max);
            assert!(
                moved > 1e-3 * case.diag,
                "{name} {scenario} {method:?}: nothing moved"
            );
            if scenario == "translate" && method != Method::Lse {
                let f = flipped(&case.mesh, p);
                assert_eq!(f, 0, "{name} {scenario} {method:?}: {f} flipped faces");
            }
        }
    }
    if methods.contains(&Method::Arap) {
        // Energy decreasing over the iterations (weights clamped at 0).
        for scenario in ["translate", "rotate45"] {
            let layout =
                Layout::resolve(&case.mesh.positions, &topo, &case.constraints(scenario)).unwrap();
            let mut arap = Arap::new(&case.mesh, &topo);
            arap.prepare(&layout).unwrap();
            arap.solve(&layout, &case.mesh.positions, 10, 0.0).unwrap();
            let h = arap.energy_history();
            assert_eq!(h.len(), 10);
            for k in 1..h.len() {
                assert!(
                    h[k] <= h[k - 1] * (1.0 + 1e-12),
                    "{name} {scenario}: energy rose at iteration {k}: {h:?}"
                );
            }
            assert!(h[9] < h[0], "{name} {scenario}: {h:?}");
        }
    }
}

const ALL: [Method; 3] = [Method::Laplacian, Method::Lse, Method::Arap];

#[test]
fn bar() {
    check_mesh("bar", &ALL);
}

#[test]
fn knight() {
    check_mesh("knight", &ALL);
}

#[test]
fn spot() {
    check_mesh("spot", &ALL);
}

#[test]
fn bunny_laplacian_arap() {
    check_mesh("bunny", &[Method::Laplacian, Method::Arap]);
}

/// LSE on bunny: a 104,502-unknown coupled system (nnz(MᵀM) ≈ 6.0 M, a factor
/// of ≈ 35 M values, ≈ 0.5 GB): too heavy for the default suite.
#[test]
#[ignore = "bunny LSE needs ~1 GB: run in release with --ignored"]
fn bunny_lse() {
    check_mesh("bunny", &[Method::Lse]);
}

/// Release-mode timing of ARAP on bunny against the harness figures
/// (CGAL 0.33 s prepare / 0.62 s for 10 iterations; libigl 0.44 s / 0.45 s).
/// Best of 5 runs (other processes share the 2 cores).
#[test]
#[ignore = "timing: run in release with --ignored --nocapture"]
fn bunny_arap_timing() {
    let case = load("bunny");
    let topo = Topology::build(&case.mesh);
    for scenario in ["translate", "rotate45"] {
        let c = case.constraints(scenario);
        let layout = Layout::resolve(&case.mesh.positions, &topo, &c).unwrap();
        let (mut t_new, mut t_prep, mut t_solve) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut reference: Option<Vec<[f64; 3]>> = None;
        let mut energy = 0.0;
        for _ in 0..5 {
            let t0 = Instant::now();
            let mut arap = Arap::new(&case.mesh, &topo);
            let t1 = Instant::now();
            assert!(arap.prepare(&layout).unwrap());
            let t2 = Instant::now();
            let s = arap.solve(&layout, &case.mesh.positions, 10, 0.0).unwrap();
            let t3 = Instant::now();
            t_new = t_new.min((t1 - t0).as_secs_f64());
            t_prep = t_prep.min((t2 - t1).as_secs_f64());
            t_solve = t_solve.min((t3 - t2).as_secs_f64());
            assert_eq!(s.iterations, 10);
            energy = s.energy.unwrap();
            match &reference {
                None => reference = Some(s.positions),
                Some(r) => assert_eq!(r, &s.positions, "solves are deterministic"),
            }
        }
        println!(
            "bunny {scenario}: new {t_new:.4} s, prepare {t_prep:.4} s, 10 iterations {t_solve:.4} s, energy {energy:.6e}"
        );
    }
}
