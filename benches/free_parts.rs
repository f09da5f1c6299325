//! What a part that nothing holds costs (docs/algorithms.md §1.5):
//! `cargo bench --bench free_parts`.
//!
//! The mesh is spot (`tests/data/meshes/spot.obj`, its fixed and handle sets
//! and first targets from `tests/data/scenarios/spot.json`) plus the built-in
//! sphere (2562 vertices) scaled to radius 0.1 beside spot's head, which
//! nothing holds. Printed, as medians of `BENCH_REPS` (default 15) runs:
//! building the neighbour sets (once per free set), placing the sphere after
//! a solve (every request), and a whole prepared solve with `follow` and
//! with `rest`, per method.

use std::sync::Arc;
use std::time::Instant;

use deformd::deform::{Constraints, Deformer, Followers, FreeParts, Method, Params, Weights};
use deformd::mesh::io::obj::read_obj;
use deformd::mesh::{templates, Connectivity, Topology, TriMesh};

#[allow(dead_code)]
mod common;
use common::{data_path, median};

fn timed(reps: usize, mut f: impl FnMut()) -> f64 {
    let samples = (0..reps.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    median(samples)
}

fn main() {
    let reps: usize = std::env::var("BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(15);
    let obj = std::fs::read(data_path("meshes/spot.obj")).expect("spot.obj");
    let spot = read_obj(&obj).expect("readable");
    let doc: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(data_path("scenarios/spot.json")).expect("spot.json"),
    )
    .expect("json");
    let ids = |k: &str| -> Vec<u32> {
        doc[k]
            .as_array()
            .expect("ids")
            .iter()
            .map(|v| v.as_u64().expect("id") as u32)
            .collect()
    };
    let (fixed, handles) = (ids("fixed"), ids("handles"));
    let targets: Vec<[f64; 3]> = doc["scenarios"][0]["handle_targets"]
        .as_array()
        .expect("targets")
        .iter()
        .map(|t| std::array::from_fn(|d| t[d].as_f64().expect("coordinate")))
        .collect();

    // The sphere beside spot's highest-z vertex.
    let top = spot
        .positions
        .iter()
        .copied()
        .max_by(|a, b| a[2].total_cmp(&b[2]))
        .expect("vertices");
    let sphere = templates::builtin("sphere").expect("sphere");
    let mut positions = spot.positions.clone();
    let o = positions.len() as u32;
    positions.extend(sphere.positions.iter().map(|p| {
        [
            top[0] + 0.2 * p[0],
            top[1] + 0.2 * p[1],
            top[2] + 0.12 + 0.2 * p[2],
        ]
    }));
    let mut triangles = spot.triangles.clone();
    triangles.extend(sphere.triangles.iter().map(|t| t.map(|i| i + o)));
    let mesh = Arc::new(TriMesh::new(positions, triangles).expect("mesh"));
    let topology = Arc::new(Topology::build(&mesh));
    let free: Vec<usize> = (1..topology.component_count()).collect();
    println!(
        "spot + sphere: {} vertices ({} in the free sphere), {} components",
        mesh.positions.len(),
        sphere.positions.len(),
        topology.component_count()
    );

    let build = timed(reps, || {
        std::hint::black_box(Followers::build(
            &mesh.positions,
            &topology,
            Connectivity::Vertex,
            &free,
        ));
    });
    let followers = Followers::build(&mesh.positions, &topology, Connectivity::Vertex, &free);
    let mut x = mesh.positions.clone();
    let apply = timed(reps, || followers.apply(&mesh.positions, &mut x));
    println!("neighbour sets (once per free set): {:.3} ms", build * 1e3);
    println!("placing the sphere (per request):   {:.3} ms", apply * 1e3);

    for method in [Method::Laplacian, Method::Arap] {
        let mut row = Vec::new();
        for policy in [FreeParts::Rest, FreeParts::Follow] {
            let c = Constraints {
                anchors: fixed.clone(),
                handles: handles
                    .iter()
                    .copied()
                    .zip(targets.iter().copied())
                    .collect(),
                free_parts: policy,
                ..Default::default()
            };
            let params = Params {
                method,
                weights: Weights::Cotangent,
                iterations: 10,
                tolerance: 0.0,
            };
            let mut d = Deformer::new(mesh.clone(), topology.clone(), params);
            let layout = d.layout(&c).expect("layout");
            d.preprocess(&layout).expect("factorization");
            d.deform_prepared(&layout, 10, 0.0).expect("solve");
            row.push(timed(reps, || {
                d.reset();
                d.deform_prepared(&layout, 10, 0.0).expect("solve");
            }));
        }
        println!(
            "{:<9} prepared solve: rest {:.3} ms, follow {:.3} ms",
            method.name(),
            row[0] * 1e3,
            row[1] * 1e3
        );
    }
}
