//! What the glTF asset tests share: the shared samples with their expected
//! counts, f32 comparisons, and the third-party clients (Khronos
//! glTF-Validator, three.js) run through node.
//!
//! The client tests are `#[ignore]`d, so `cargo test` lists them as ignored
//! (and counts them in its summary) rather than passing them unrun; they run
//! with `cargo test --test NAME -- --ignored` after `npm ci` in tests/clients,
//! as `.ci/run` does. Run without the clients they fail. Under `CI=true`
//! (which `.ci/run` exports) absent clients also fail the default suite, in
//! each file's `node_clients_are_installed_under_ci`.
#![allow(dead_code)]

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

pub mod authored;
#[allow(unused_imports)] // not every test file that includes this module builds assets
pub use authored::{f32_bytes, gltf_with_buffers, parse_gltf};

/// (file stem, welded solver vertices, triangles), from the table of
/// tests/data/gltf/SOURCES.md.
/// SimpleMeshes is the documented exception: its one mesh is instanced by
/// two nodes and the importer welds per world transform (src/mesh/io/asset.rs,
/// `weld_by_transform` and the module doc: vertices under different world
/// matrices are never merged), so the two instances are 3 + 3 = 6 solver
/// vertices and 2 triangles, not the table's 3 / 1.
pub const MODELS: [(&str, usize, usize); 8] = [
    ("Box", 8, 12),
    ("BoxTextured", 8, 12),
    ("Duck", 2108, 4212),
    ("BoxAnimated", 88, 254),
    ("SimpleMeshes", 6, 2),
    ("RiggedSimple", 96, 188),
    ("TriangleWithoutIndices", 3, 1),
    ("SimpleSparseAccessor", 14, 12),
];

pub fn data_bounds(p: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for v in p {
        for k in 0..3 {
            lo[k] = lo[k].min(v[k]);
            hi[k] = hi[k].max(v[k]);
        }
    }
    (lo, hi)
}

/// Equal within `tol`, relative to the larger magnitude.
pub fn close32(a: &[f32; 3], b: &[f32; 3], tol: f32) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (x - y).abs() <= tol * (1.0 + x.abs().max(y.abs())))
}

pub fn clients_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/clients")
}

/// Whether the environment says this is a CI run (`CI` set, and not to
/// `false` or `0`).
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false" && v != "0")
}

/// Fails unless `npm ci` has installed the clients: the first line of every
/// client test, and of the whole default suite under `CI=true` (see
/// [`require_clients_under_ci`]).
pub fn require_clients() {
    let modules = clients_dir().join("node_modules");
    assert!(
        modules.is_dir(),
        "{} is absent: run `npm ci` in tests/clients (bash .ci/run does) \
         for the Khronos glTF-Validator and three.js checks",
        modules.display()
    );
}

/// Under `CI=true`, [`require_clients`]; a local run without the clients
/// shows the client tests as ignored instead.
pub fn require_clients_under_ci() {
    if in_ci() {
        require_clients();
    }
}

/// Run a client script over every file at once; one JSON report per file.
pub fn run_node(script: &str, files: &[String]) -> HashMap<String, Value> {
    let out = Command::new("node")
        .arg(clients_dir().join(script))
        .args(files)
        .output()
        .expect("node runs");
    let reports: HashMap<String, Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("{script}: {e}: {l}"));
            (v["file"].as_str().expect("file").to_string(), v)
        })
        .collect();
    for f in files {
        assert!(
            reports.contains_key(f),
            "{script}: no report for {f}; stderr: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    reports
}

/// Warning codes (severity 1) of a validator report.
pub fn warning_codes(r: &Value) -> BTreeSet<String> {
    r["codes"]
        .as_array()
        .expect("codes")
        .iter()
        .filter(|c| c["severity"] == 1)
        .map(|c| c["code"].as_str().expect("code").to_string())
        .collect()
}
