//! The API over real HTTP: templates, full sessions for every method on a
//! built-in and on spot.obj, HTTP == library, factorize-once, negotiation.

mod common;

use std::sync::Arc;

use common::*;
use deformd::deform::{Constraints, Deformer, Method, Params, Weights};
use deformd::session::Template;
use serde_json::{json, Value};

/// Rest positions of a template, over HTTP.
async fn rest(app: &TestApp, id: &str) -> Vec<[f64; 3]> {
    let (s, v) = app
        .get_json(&format!("/v1/templates/{id}?format=json"))
        .await;
    assert_eq!(s, 200);
    assert_eq!(v["template"], id);
    positions(&v)
}

/// Vertices with `lo <= p[axis] <= hi`.
fn band(p: &[[f64; 3]], axis: usize, lo: f64, hi: f64) -> Vec<u32> {
    (0..p.len())
        .filter(|&i| p[i][axis] >= lo && p[i][axis] <= hi)
        .map(|i| i as u32)
        .collect()
}

fn bbox_y(p: &[[f64; 3]]) -> (f64, f64) {
    p.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), q| {
            (a.min(q[1]), b.max(q[1]))
        })
}

fn big_box(axis_lo: f64, axis_hi: f64) -> Value {
    json!({"min": [-1e3, axis_lo, -1e3], "max": [1e3, axis_hi, 1e3]})
}

/// A whole session on `template` with `method`: bottom band anchored, top
/// band moved; hard constraints exact; factorize once; answers negotiated.
async fn full_session(app: &TestApp, template: &str, method: &str) {
    let rest = rest(app, template).await;
    let (y0, y1) = bbox_y(&rest);
    let h = y1 - y0;
    let (alo, ahi) = (y0 - 1e-9, y0 + 0.1 * h);
    let (hlo, hhi) = (y1 - 0.1 * h, y1 + 1e-9);
    let anchors = band(&rest, 1, alo, ahi);
    let top = band(&rest, 1, hlo, hhi);
    assert!(!anchors.is_empty() && !top.is_empty());

    let s = app
        .session(json!({"template": template, "method": method, "iterations": 5, "anchors": {"box": big_box(alo, ahi)}}))
        .await;
    let id = s["id"].as_str().unwrap().to_string();
    assert_eq!(id.len(), 32, "128-bit hex id");
    assert_eq!(s["revision"], 0);
    assert_eq!(s["method"], method);
    assert_eq!(s["anchors"], anchors.len());
    assert_eq!(s["vertices"], rest.len());

    let t = [0.2 * h, 0.0, 0.05 * h];
    let body = json!({"handles": [{"name": "top", "box": big_box(hlo, hhi), "translation": t}]});
    let (timing, v) = app.move_ok(&id, &body).await;
    assert_eq!(v["session"], id.as_str());
    assert_eq!(v["revision"], 1);
    assert_eq!(v["refactorized"], true);
    assert!(timing.contains("factorize;dur="), "{timing}");
    assert!(
        timing.contains("solve;dur=") && timing.contains("encode;dur="),
        "{timing}"
    );
    assert!(
        v["max_constraint_error"].as_f64().unwrap() < 1e-9,
        "{}",
        v["max_constraint_error"]
    );
    assert!(v["iterations"].as_u64().unwrap() >= 1);
    for k in ["solve", "encode"] {
        assert!(v["timings_ms"][k].as_f64().unwrap() >= 0.0);
    }
    let p = positions(&v);
    assert_eq!(p.len(), rest.len());
    assert!(p.iter().flatten().all(|c| c.is_finite()));
    for &i in &top {
        let r = rest[i as usize];
        let q = p[i as usize];
        let err = ((q[0] - r[0] - t[0]).powi(2)
            + (q[1] - r[1] - t[1]).powi(2)
            + (q[2] - r[2] - t[2]).powi(2))
        .sqrt();
        assert!(err < 1e-9, "handle vertex {i} off by {err}");
    }
    for &i in &anchors {
        assert!(
            max_diff(&[p[i as usize]], &[rest[i as usize]]) < 1e-9,
            "anchor {i} moved"
        );
    }
    // The middle of the shape moved, but less than the handle.
    let mid = band(&rest, 1, y0 + 0.45 * h, y0 + 0.55 * h);
    let dx: f64 = mid
        .iter()
        .map(|&i| p[i as usize][0] - rest[i as usize][0])
        .sum::<f64>()
        / mid.len() as f64;
    assert!(
        dx > 0.01 * t[0] && dx < t[0],
        "{method} middle moved {dx} of {}",
        t[0]
    );

    // Same constrained set, new targets: no refactorization.
    let body2 =
        json!({"handles": [{"box": big_box(hlo, hhi), "translation": [0.1 * h, 0.0, 0.0]}]});
    let (timing, v) = app.move_ok(&id, &body2).await;
    assert_eq!(v["revision"], 2);
    assert_eq!(v["refactorized"], false, "same set must not refactorize");
    assert!(!timing.contains("factorize"), "{timing}");
    assert!(timing.contains("solve;dur="), "{timing}");
    assert!(v["max_constraint_error"].as_f64().unwrap() < 1e-9);

    // A changed set refactorizes.
    let body3 = json!({"handles": [{"vertices": [top[0]], "positions": [[rest[top[0] as usize][0] + 0.1 * h, rest[top[0] as usize][1], rest[top[0] as usize][2]]]}]});
    let (timing, v) = app.move_ok(&id, &body3).await;
    assert_eq!(v["revision"], 3);
    assert_eq!(v["refactorized"], true);
    assert!(timing.contains("factorize;dur="), "{timing}");

    // Summary reflects the handle set.
    let (st, sum) = app.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(st, 200);
    assert_eq!(sum["revision"], 3);
    assert_eq!(
        sum["handles"],
        json!([{"name": null, "vertices": 1, "target": "positions"}])
    );

    // GLB by default, with ETag and revision header.
    let r = app.get(&format!("/v1/sessions/{id}/mesh")).await;
    assert_eq!(r.status(), 200);
    assert_eq!(header(&r, "content-type"), "model/gltf-binary");
    assert_eq!(header(&r, "etag"), "\"3\"");
    assert_eq!(header(&r, "deformd-revision"), "3");
    let glb = r.bytes().await.unwrap();
    assert_eq!(&glb[0..4], b"glTF");
    let gltf = app
        .client
        .get(app.at(&format!("/v1/sessions/{id}/mesh")))
        .header("accept", "model/gltf+json")
        .send()
        .await
        .unwrap();
    assert_eq!(header(&gltf, "content-type"), "model/gltf+json");
    let doc: Value = gltf.json().await.unwrap();
    assert_eq!(doc["asset"]["version"], "2.0");
    assert!(doc["buffers"][0]["uri"]
        .as_str()
        .unwrap()
        .starts_with("data:"));
    // The mesh endpoint answers the acknowledged positions.
    let (rev, now) = app.state(&id).await;
    assert_eq!(rev, 3);
    assert_eq!(now, positions(&v));
    // If-None-Match with the current revision: 304.
    let r = app
        .client
        .get(app.at(&format!("/v1/sessions/{id}/mesh")))
        .header("if-none-match", "\"3\"")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 304);

    let r = app
        .client
        .delete(app.at(&format!("/v1/sessions/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    assert_eq!(app.get(&format!("/v1/sessions/{id}")).await.status(), 404);
}

#[tokio::test]
async fn full_sessions_on_the_builtin_bar() {
    let app = spawn_app().await;
    for m in ["laplacian", "lse", "arap"] {
        full_session(&app, "bar", m).await;
    }
    app.stop().await;
}

#[tokio::test]
async fn full_sessions_on_spot_uploaded_as_obj() {
    let app = spawn_app().await;
    let bytes = std::fs::read(data_path("meshes/spot.obj")).unwrap();
    let t = upload(&app, bytes, "model/obj", "spot").await;
    assert_eq!(t["name"], "spot");
    assert_eq!(t["builtin"], false);
    assert_eq!(t["vertices"], 2930);
    assert!(t["faces"].as_u64().unwrap() > 5000);
    assert_eq!(t["components"], 1);
    let id = t["id"].as_str().unwrap().to_string();
    for m in ["laplacian", "lse", "arap"] {
        full_session(&app, &id, m).await;
    }
    // Listing: built-ins first, then the upload.
    let (_, list) = app.get_json("/v1/templates").await;
    let ids: Vec<&str> = list["templates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["id"].as_str().unwrap())
        .collect();
    assert_eq!(&ids[..5], &["bar", "cylinder", "sphere", "plane", "torus"]);
    assert_eq!(ids[5], id);
    // Deleting the upload: 204, then 404.
    let r = app
        .client
        .delete(app.at(&format!("/v1/templates/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    assert_eq!(app.get(&format!("/v1/templates/{id}")).await.status(), 404);
    app.stop().await;
}

#[tokio::test]
async fn builtin_templates_are_listed_with_their_figures() {
    let app = spawn_app().await;
    let (s, v) = app.get_json("/v1/templates").await;
    assert_eq!(s, 200);
    let list = v["templates"].as_array().unwrap();
    assert_eq!(list.len(), 5);
    for t in list {
        for k in [
            "id",
            "name",
            "builtin",
            "vertices",
            "faces",
            "components",
            "boundary_loops",
            "bbox",
        ] {
            assert!(!t[k].is_null(), "{k} missing in {t}");
        }
        assert_eq!(t["builtin"], true);
        let tpl = Template::builtin(t["id"].as_str().unwrap()).unwrap();
        assert_eq!(t["vertices"], tpl.mesh.positions.len());
        assert_eq!(t["faces"], tpl.mesh.triangles.len());
        let (lo, hi) = (&t["bbox"]["min"], &t["bbox"]["max"]);
        for d in 0..3 {
            assert!(lo[d].as_f64().unwrap() < hi[d].as_f64().unwrap() || t["id"] == "plane");
        }
    }
    let plane = list.iter().find(|t| t["id"] == "plane").unwrap();
    assert_eq!(plane["boundary_loops"], 1);
    let bar = list.iter().find(|t| t["id"] == "bar").unwrap();
    assert_eq!(bar["boundary_loops"], 0);
    assert_eq!(bar["components"], 1);
    // Templates at rest, negotiated.
    let r = app.get("/v1/templates/torus").await;
    assert_eq!(header(&r, "content-type"), "model/gltf-binary");
    assert_eq!(&r.bytes().await.unwrap()[0..4], b"glTF");
    let r = app
        .client
        .get(app.at("/v1/templates/torus"))
        .header("accept", "application/json")
        .send()
        .await
        .unwrap();
    let v: Value = r.json().await.unwrap();
    assert_eq!(
        v["triangles"].as_array().unwrap().len(),
        Template::builtin("torus").unwrap().mesh.triangles.len()
    );
    app.stop().await;
}

/// The same deformation through HTTP and through the library: same positions.
#[tokio::test]
async fn http_answers_equal_the_library() {
    let app = spawn_app().await;
    let tpl = Template::builtin("bar").unwrap();
    let rest = tpl.mesh.positions.clone();
    let anchors = band(&rest, 1, -1.0, 0.05);
    let top = band(&rest, 1, 0.95, 2.0);
    let t = [0.15, 0.0, -0.05];
    for (name, method) in [
        ("laplacian", Method::Laplacian),
        ("lse", Method::Lse),
        ("arap", Method::Arap),
    ] {
        let s = app
            .session(json!({"template": "bar", "method": name, "weights": "cotangent", "iterations": 4, "tolerance": 0.0, "anchors": {"vertices": anchors}}))
            .await;
        let id = s["id"].as_str().unwrap();
        let (_, v) = app
            .move_ok(
                id,
                &json!({"handles": [{"vertices": top, "translation": t}]}),
            )
            .await;
        let http = positions(&v);

        let params = Params {
            method,
            weights: Weights::Cotangent,
            iterations: 4,
            tolerance: 0.0,
        };
        let mut d = Deformer::new(
            Arc::new(tpl.mesh.as_ref().clone()),
            tpl.topology.clone(),
            params,
        );
        let c = Constraints {
            anchors: anchors.clone(),
            handles: top
                .iter()
                .map(|&i| {
                    (
                        i,
                        [
                            rest[i as usize][0] + t[0],
                            rest[i as usize][1] + t[1],
                            rest[i as usize][2] + t[2],
                        ],
                    )
                })
                .collect(),
            ..Constraints::default()
        };
        let lib = d.deform(&c).unwrap();
        let diff = max_diff(&http, &lib.solution.positions);
        assert!(diff <= 1e-12, "{name}: HTTP and library differ by {diff}");
        assert_eq!(v["iterations"], lib.solution.iterations);
    }
    app.stop().await;
}

/// Selectors and targets: sphere + transform, box + positions, soft weights.
#[tokio::test]
async fn selector_and_target_forms() {
    let app = spawn_app().await;
    let rest = rest(&app, "bar").await;
    let s = app.session(json!({"template": "bar", "method": "laplacian", "anchors": {"box": big_box(-1.0, 0.05)}})).await;
    let id = s["id"].as_str().unwrap();
    // A column-major rotation by 90 degrees about y, plus a lift of 0.1.
    let m = [
        0.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 1.0,
    ];
    let center = [0.0, 1.0, 0.0];
    let sel = (0..rest.len())
        .filter(|&i| {
            let p = rest[i];
            (p[0] - center[0]).powi(2) + (p[1] - center[1]).powi(2) + (p[2] - center[2]).powi(2)
                <= 0.15f64.powi(2)
        })
        .collect::<Vec<_>>();
    assert!(!sel.is_empty());
    let (_, v) = app
        .move_ok(id, &json!({"handles": [{"name": "tip", "sphere": {"center": center, "radius": 0.15}, "transform": m}]}))
        .await;
    let p = positions(&v);
    for &i in &sel {
        let r = rest[i];
        let want = [r[2], r[1] + 0.1, -r[0]];
        assert!(max_diff(&[p[i]], &[want]) < 1e-9, "vertex {i}");
    }
    // Soft handles: near the targets, not exact; the system refactorizes.
    let top = band(&rest, 1, 0.95, 2.0);
    let targets: Vec<[f64; 3]> = top
        .iter()
        .map(|&i| {
            [
                rest[i as usize][0] + 0.1,
                rest[i as usize][1],
                rest[i as usize][2],
            ]
        })
        .collect();
    let (_, v) = app
        .move_ok(id, &json!({"handles": [{"box": big_box(0.95, 2.0), "positions": targets}], "weight": 1000.0}))
        .await;
    assert_eq!(v["refactorized"], true);
    let err = v["max_constraint_error"].as_f64().unwrap();
    assert!(err > 0.0 && err < 0.05, "soft error {err}");
    // The same soft weight again: no refactorization.
    let (_, v) = app
        .move_ok(id, &json!({"handles": [{"box": big_box(0.95, 2.0), "translation": [0.05, 0.0, 0.0]}], "weight": 1000.0}))
        .await;
    assert_eq!(v["refactorized"], false);
    // Clearing the handles: back to rest.
    let (_, v) = app.move_ok(id, &json!({"handles": []})).await;
    assert!(max_diff(&positions(&v), &rest) < 1e-9);
    app.stop().await;
}

#[tokio::test]
async fn format_override_and_uploads_of_every_format() {
    let app = spawn_app().await;
    let s = app
        .session(json!({"template": "sphere", "method": "laplacian"}))
        .await;
    let id = s["id"].as_str().unwrap();
    for (f, ct) in [
        ("glb", "model/gltf-binary"),
        ("gltf", "model/gltf+json"),
        ("json", "application/json"),
    ] {
        let r = app
            .client
            .get(app.at(&format!("/v1/sessions/{id}/mesh?format={f}")))
            .header("accept", "text/html")
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        assert_eq!(header(&r, "content-type"), ct);
        assert_eq!(header(&r, "etag"), "\"0\"");
    }
    // A GLB answer uploaded again is the same template.
    let glb = app
        .get("/v1/templates/torus")
        .await
        .bytes()
        .await
        .unwrap()
        .to_vec();
    let gltf = app
        .client
        .get(app.at("/v1/templates/torus?format=gltf"))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap()
        .to_vec();
    let off =
        b"OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n".to_vec();
    let torus = Template::builtin("torus").unwrap();
    let a = upload(&app, glb, "model/gltf-binary", "t1").await;
    let b = upload(&app, gltf, "model/gltf+json", "t2").await;
    for t in [&a, &b] {
        assert_eq!(t["vertices"], torus.mesh.positions.len());
        assert_eq!(t["faces"], torus.mesh.triangles.len());
    }
    let c = upload(&app, off.clone(), "model/off", "tet").await;
    assert_eq!(c["vertices"], 4);
    assert_eq!(c["faces"], 4);
    let d = upload(&app, off, "text/plain", "sniffed").await;
    assert_eq!(d["vertices"], 4);
    app.stop().await;
}

/// `roi` at session creation: vertices outside it never move, for every method.
#[tokio::test]
async fn roi_keeps_everything_outside_it_at_rest() {
    let app = spawn_app().await;
    let rest = rest(&app, "bar").await;
    for method in ["laplacian", "lse", "arap"] {
        let s = app
            .session(
                json!({"template": "bar", "method": method, "roi": {"box": big_box(0.5, 2.0)}}),
            )
            .await;
        let id = s["id"].as_str().unwrap().to_string();
        let (_, body) = app
            .move_ok(
                &id,
                &json!({"handles": [{"box": big_box(0.98, 2.0), "translation": [0.2, 0, 0]}]}),
            )
            .await;
        let x = positions(&body);
        assert!(body["max_constraint_error"].as_f64().unwrap() < 1e-9);
        let outside = band(&rest, 1, -1.0, 0.5 - 1e-12);
        assert!(!outside.is_empty());
        for v in outside {
            assert_eq!(
                x[v as usize], rest[v as usize],
                "{method}: vertex {v} moved"
            );
        }
        let inside = band(&rest, 1, 0.7, 0.9);
        assert!(inside
            .iter()
            .all(|&v| x[v as usize][0] > rest[v as usize][0] + 0.01));
    }
}

/// Two handles that share a vertex: the shared vertex takes the target of
/// the handle listed last (hard constraints), in either order.
#[tokio::test]
async fn a_vertex_in_two_handles_takes_the_last_handles_target() {
    let app = spawn_app().await;
    let rest = rest(&app, "bar").await;
    let s = app
        .session(json!({"template": "bar", "method": "laplacian", "anchors": {"box": big_box(-1.0, 0.05)}}))
        .await;
    let id = s["id"].as_str().unwrap().to_string();
    let top = band(&rest, 1, 0.95, 2.0);
    assert!(top.len() >= 3);
    let (a, b, c) = (top[0], top[1], top[2]);
    let (ta, tc) = ([0.1, 0.0, 0.0], [0.0, 0.0, 0.2]);
    let moved = |v: u32, t: [f64; 3]| {
        let r = rest[v as usize];
        [r[0] + t[0], r[1] + t[1], r[2] + t[2]]
    };
    for (revision, first_ac) in [(1, true), (2, false)] {
        let h_ab = json!({"vertices": [a, b], "translation": ta});
        let h_bc = json!({"vertices": [b, c], "translation": tc});
        let handles = if first_ac { [h_ab, h_bc] } else { [h_bc, h_ab] };
        let r = app
            .client
            .put(app.at(&format!("/v1/sessions/{id}/handles?format=json")))
            .json(&json!({ "handles": handles }))
            .send()
            .await
            .expect("PUT");
        assert_eq!(r.status().as_u16(), 200);
        let v: Value = r.json().await.expect("json");
        assert_eq!(v["revision"], revision);
        assert!(v["max_constraint_error"].as_f64().unwrap() < 1e-9, "{v}");
        let p = positions(&v);
        let tb = if first_ac { tc } else { ta };
        for (vertex, t) in [(a, ta), (b, tb), (c, tc)] {
            let e = max_diff(&[p[vertex as usize]], &[moved(vertex, t)]);
            assert!(
                e < 1e-9,
                "handles {handles:?}: vertex {vertex} is {e} off its target"
            );
        }
        // The mesh the session keeps agrees.
        let (rev, kept) = app.state(&id).await;
        assert_eq!(rev, revision);
        assert!(max_diff(&kept, &p) < 1e-12);
    }
    app.stop().await;
}
