//! `PUT /handles` is idempotent: a repeat of the current handle set — the
//! same resolved constraints, however the request spells them — leaves the
//! same state (positions, revision, ETag), also right after a restart and
//! whatever representation it asks for; a different set solves as before.

mod common;

use common::*;
use deformd::mesh::io::{Asset, Format};
use serde_json::{json, Value};

fn bottom() -> Value {
    json!({"box": {"min": [-1, -1, -1], "max": [1, 0.05, 1]}})
}

/// Handle set A on the bar's top face, spelled as a box selector.
fn set_a() -> Value {
    json!({"handles": [{"box": {"min": [-1, 0.95, -1], "max": [1, 2, 1]}, "translation": [0.3, 0, 0.1]}]})
}

/// Handle set B: the same vertices elsewhere.
fn set_b() -> Value {
    json!({"handles": [{"box": {"min": [-1, 0.95, -1], "max": [1, 2, 1]}, "translation": [-0.2, 0, 0]}]})
}

async fn open(app: &TestApp, method: &str) -> String {
    let s = app
        .session(json!({"template": "bar", "method": method, "iterations": 4, "anchors": bottom()}))
        .await;
    s["id"].as_str().unwrap().to_string()
}

/// `PUT /handles` with `body` as `format` (`json`, `glb`, `gltf`), optionally
/// with an `If-Match`; (status, revision header, ETag, body).
async fn put(
    app: &TestApp,
    id: &str,
    body: &Value,
    format: &str,
    if_match: Option<&str>,
) -> (u16, String, String, Vec<u8>) {
    let mut r = app
        .client
        .put(app.at(&format!("/v1/sessions/{id}/handles?format={format}")))
        .json(body);
    if let Some(m) = if_match {
        r = r.header("if-match", m);
    }
    let r = r.send().await.expect("PUT");
    let status = r.status().as_u16();
    let rev = header(&r, "deformd-revision");
    let etag = header(&r, "etag");
    (status, rev, etag, r.bytes().await.unwrap().to_vec())
}

fn json_of(body: &[u8]) -> Value {
    serde_json::from_slice(body).expect("JSON answer")
}

/// The positions of a JSON answer, bit for bit.
fn bits(v: &Value) -> Vec<[u64; 3]> {
    positions(v).iter().map(|p| p.map(f64::to_bits)).collect()
}

/// The welded positions of a GLB or .gltf answer, as the library reads them.
fn decoded(body: &[u8], format: Format) -> Vec<[u64; 3]> {
    let asset = Asset::import(body, format, 1_000_000).expect("a readable glTF answer");
    asset
        .mesh()
        .positions
        .iter()
        .map(|p| p.map(f64::to_bits))
        .collect()
}

#[tokio::test]
async fn arap_repeat_changes_nothing_and_a_new_set_solves() {
    let app = spawn_app().await;
    let id = open(&app, "arap").await;
    let (st, rev, etag, body) = put(&app, &id, &set_a(), "json", None).await;
    assert_eq!((st, rev.as_str(), etag.as_str()), (200, "1", "\"1\""));
    let first = json_of(&body);
    assert_eq!(first["revision"], 1);

    // The same set, spelled differently: keys reordered, numbers written
    // otherwise, the box's vertices listed instead of the box.
    let (_, mesh) = app.get_json("/v1/templates/bar?format=json").await;
    let top: Vec<u32> = positions(&mesh)
        .iter()
        .enumerate()
        .filter(|(_, p)| p[1] >= 0.95)
        .map(|(i, _)| i as u32)
        .collect();
    let spellings = [
        set_a(),
        json!({"handles": [{"translation": [3e-1, 0.0, 1.0e-1], "box": {"max": [1.0, 2, 1], "min": [-1, 0.95, -1]}}], "weight": null}),
        json!({"handles": [{"vertices": top, "translation": [0.3, 0, 0.1]}]}),
    ];
    for (k, a) in spellings.iter().enumerate() {
        let (st, rev, etag, body) = put(&app, &id, a, "json", None).await;
        assert_eq!(
            (st, rev.as_str(), etag.as_str()),
            (200, "1", "\"1\""),
            "spelling {k}"
        );
        let again = json_of(&body);
        assert_eq!(again["revision"], 1, "spelling {k}");
        assert_eq!(again["refactorized"], false, "spelling {k}");
        assert_eq!(bits(&again), bits(&first), "spelling {k}: positions moved");
        assert_eq!(
            again["max_constraint_error"], first["max_constraint_error"],
            "spelling {k}: the figures of the solve that made the mesh"
        );
    }
    assert_eq!(app.state(&id).await.0, 1);

    // GLB and .gltf answers of the repeat: the acknowledged mesh, exactly.
    let (st, rev, _, glb) = put(&app, &id, &set_a(), "glb", None).await;
    assert_eq!((st, rev.as_str()), (200, "1"));
    let stored = app.get(&format!("/v1/sessions/{id}/mesh?format=glb")).await;
    assert_eq!(glb, stored.bytes().await.unwrap().to_vec(), "GLB differs");
    let (st, rev, _, gltf) = put(&app, &id, &set_a(), "gltf", None).await;
    assert_eq!((st, rev.as_str()), (200, "1"));
    assert_eq!(decoded(&glb, Format::Glb), decoded(&gltf, Format::Gltf));
    let (_, _, _, glb2) = put(&app, &id, &set_a(), "glb", None).await;
    assert_eq!(glb2, glb, "two GLB repeats differ");

    // A stale If-Match is still refused; the current one is answered.
    let r = app
        .client
        .put(app.at(&format!("/v1/sessions/{id}/handles?format=json")))
        .header("if-match", "\"0\"")
        .json(&set_a())
        .send()
        .await
        .unwrap();
    let p = problem(r, 412, "stale-revision").await;
    assert_eq!(p["field"], "If-Match");
    let (st, rev, _, body) = put(&app, &id, &set_a(), "json", Some("\"1\"")).await;
    assert_eq!((st, rev.as_str()), (200, "1"));
    assert_eq!(bits(&json_of(&body)), bits(&first));

    // A different set solves: r + 1; then A again is not a repeat: r + 2.
    let (st, rev, _, body) = put(&app, &id, &set_b(), "json", Some("\"1\"")).await;
    assert_eq!((st, rev.as_str()), (200, "2"));
    assert_ne!(bits(&json_of(&body)), bits(&first));
    let (st, rev, _, body) = put(&app, &id, &set_a(), "json", None).await;
    assert_eq!((st, rev.as_str()), (200, "3"));
    let back = json_of(&body);
    assert!(back["max_constraint_error"].as_f64().unwrap() < 1e-9);
    println!(
        "A, B, A: the last A is {:.2e} from the first (warm start from B)",
        max_diff(&positions(&back), &positions(&first))
    );
    // ... and its repeat is one again.
    let (_, rev, _, body) = put(&app, &id, &set_a(), "json", None).await;
    assert_eq!(rev, "3");
    assert_eq!(bits(&json_of(&body)), bits(&back));
    app.stop().await;
}

/// What makes a set different: a weight, a name, another target.
#[tokio::test]
async fn the_weight_and_names_are_part_of_the_set() {
    let app = spawn_app().await;
    let id = open(&app, "arap").await;
    let top = json!({"min": [-1, 0.95, -1], "max": [1, 2, 1]});
    let steps = [
        (
            json!({"handles": [{"box": top, "translation": [0.3, 0, 0.1]}]}),
            1,
        ),
        (
            json!({"handles": [{"box": top, "translation": [0.3, 0, 0.1]}], "weight": 10}),
            2,
        ),
        (
            json!({"handles": [{"box": top, "translation": [0.3, 0, 0.1]}], "weight": 10.0}),
            2,
        ),
        (
            json!({"handles": [{"box": top, "translation": [0.3, 0, 0.1]}], "weight": 20}),
            3,
        ),
        (
            json!({"handles": [{"name": "top", "box": top, "translation": [0.3, 0, 0.1]}], "weight": 20}),
            4,
        ),
        (
            json!({"handles": [{"name": "top", "box": top, "translation": [0.3, 0, 0.1]}], "weight": 20}),
            4,
        ),
        (json!({"handles": []}), 5),
        (json!({"handles": []}), 5),
    ];
    for (k, (body, want)) in steps.iter().enumerate() {
        let (st, rev, _, _) = put(&app, &id, body, "json", None).await;
        assert_eq!((st, rev), (200, want.to_string()), "step {k}: {body}");
    }
    let (_, summary) = app.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(summary["revision"], 5);
    app.stop().await;
}

#[tokio::test]
async fn linear_methods_repeat_without_a_new_revision() {
    let app = spawn_app().await;
    for method in ["laplacian", "lse"] {
        let id = open(&app, method).await;
        let (_, first) = app.move_ok(&id, &set_a()).await;
        let (timing, again) = app.move_ok(&id, &set_a()).await;
        assert_eq!(again["revision"], 1, "{method}");
        assert_eq!(bits(&again), bits(&first), "{method}");
        assert!(!timing.contains("solve;"), "{method}: {timing}");
        let (_, b) = app.move_ok(&id, &set_b()).await;
        assert_eq!(b["revision"], 2, "{method}");
        let (_, back) = app.move_ok(&id, &set_a()).await;
        assert_eq!(back["revision"], 3, "{method}");
        assert!(max_diff(&positions(&back), &positions(&first)) < 1e-9);
    }
    app.stop().await;
}

/// The record remembers what it was solved for: after a restart, the first
/// repeat of the last set is a no-op too (no engine is even built).
#[tokio::test]
async fn a_repeat_after_a_restart_changes_nothing() {
    let dir = TempDir::new("idem-restart");
    let app = spawn_in(dir.path(), |_| {}).await;
    let id = open(&app, "arap").await;
    app.move_ok(&id, &set_b()).await;
    let (_, acknowledged) = app.move_ok(&id, &set_a()).await;
    assert_eq!(acknowledged["revision"], 2);
    app.stop().await;

    let app = spawn_in(dir.path(), |_| {}).await;
    let (timing, again) = app.move_ok(&id, &set_a()).await;
    assert_eq!(again["revision"], 2);
    assert_eq!(again["refactorized"], false);
    assert_eq!(bits(&again), bits(&acknowledged));
    assert!(!timing.contains("solve;"), "{timing}");
    assert_eq!(app.service.stats().engine_bytes, 0, "nothing factorized");
    assert_eq!(app.state(&id).await.0, 2);
    // A different set still solves, from the acknowledged positions.
    let (_, b) = app.move_ok(&id, &set_b()).await;
    assert_eq!(b["revision"], 3);
    assert_eq!(b["refactorized"], true);
    app.stop().await;
}
