//! The three methods on the real test meshes (`tests/data/meshes/*.obj`,
//! fixed and handle sets of `tests/data/scenarios/<mesh>.json`): constraints
//! met, finite positions, no flipped triangles for the translation (ARAP and
//! Laplacian), ARAP energy decreasing over the iterations.
//!
//! Bunny (34,834 vertices) runs with all three methods; timings are in
//! `benches/engine.rs`.

use std::sync::Arc;

use deformd::deform::arap::Arap;
use deformd::deform::{Constraints, Deformer, Layout, Method, Params, PreparedMethod, Weights};
use deformd::mesh::io::obj::read_obj;
use deformd::mesh::{Topology, TriMesh};

mod common;
use common::data_path;

struct Case {
    mesh: TriMesh,
    fixed: Vec<u32>,
    handles: Vec<u32>,
    /// (scenario name, handle targets).
    scenarios: Vec<(String, Vec<[f64; 3]>)>,
    diag: f64,
}

fn load(name: &str) -> Case {
    let bytes = std::fs::read(data_path(&format!("meshes/{name}.obj"))).unwrap();
    let s = read_obj(&bytes).unwrap();
    let mesh = TriMesh::new(s.positions, s.triangles).unwrap();
    let text = std::fs::read_to_string(data_path(&format!("scenarios/{name}.json"))).unwrap();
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
    // ARAP positions per scenario, from the shared factorization.
    let mut arap_positions = Vec::new();
    for &method in methods {
        // Both scenarios constrain the same vertices: one factorization.
        let mut d = Deformer::new(mesh.clone(), topo.clone(), params(method));
        for (k, scenario) in ["translate", "rotate45"].into_iter().enumerate() {
            let c = case.constraints(scenario);
            // Iterative methods start from rest in every scenario.
            d.reset();
            let out = d.deform(&c).unwrap();
            assert_eq!(
                out.refactorized,
                k == 0,
                "{name} {scenario} {method:?}: factorized once for both scenarios"
            );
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
            if method == Method::Arap {
                arap_positions.push(out.solution.positions);
            }
        }
    }
    if methods.contains(&Method::Arap) {
        // Energy decreasing over the iterations (weights clamped at 0), and a
        // fresh factorization giving the same positions: solves are deterministic.
        for (scenario, reused) in ["translate", "rotate45"].into_iter().zip(&arap_positions) {
            let layout =
                Layout::resolve(&case.mesh.positions, &topo, &case.constraints(scenario)).unwrap();
            let mut arap = Arap::new(&case.mesh, &topo);
            arap.prepare(&layout).unwrap();
            let s = arap.solve(&layout, &case.mesh.positions, 10, 0.0).unwrap();
            assert!(
                &s.positions == reused,
                "{name} {scenario}: a fresh ARAP solve differs from the Deformer's"
            );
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

/// LSE on bunny: a 104,502-unknown coupled system (nnz(MᵀM) ≈ 6.0 M, a
/// factor of ≈ 35 M values, ≈ 0.5 GB), which the default
/// `limits.max_lse_vertices` admits. Both scenarios share one factorization.
#[test]
fn bunny_lse() {
    let limit = deformd::config::Config::default().limits.max_lse_vertices;
    let n = load("bunny").mesh.positions.len();
    assert!(
        n <= limit,
        "bunny ({n} vertices) is over max_lse_vertices {limit}"
    );
    check_mesh("bunny", &[Method::Lse]);
}
