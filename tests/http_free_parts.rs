//! Parts that nothing holds over HTTP (docs/http.md `free_parts`): an OBJ of
//! two separate parts, a bar and a small cube beside its top; the bar is
//! anchored and dragged. With `follow` (the default) the cube moves with the
//! bar, with `rest` it stays; a bad value is a 422 at `/free_parts`.

mod common;

use common::*;
use deformd::mesh::templates;
use serde_json::{json, Value};

/// The built-in bar and a cube of side 0.06 beside its top, as OBJ text,
/// and the number of the bar's vertices (the cube's 8 follow).
fn two_parts_obj() -> (Vec<u8>, usize) {
    let bar = templates::builtin("bar").unwrap();
    let mut s = String::new();
    for p in &bar.positions {
        s += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    let (lo, hi) = ([0.13, 0.85, -0.03], [0.19, 0.91, 0.03]);
    for k in 0..8 {
        let c = |d: usize| if k >> d & 1 == 1 { hi[d] } else { lo[d] };
        s += &format!("v {} {} {}\n", c(0), c(1), c(2));
    }
    for t in &bar.triangles {
        s += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    // Cube corner k has bit d set when coordinate d is at its maximum.
    let o = bar.positions.len() + 1;
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    for q in quads {
        s += &format!("f {} {} {} {}\n", q[0] + o, q[1] + o, q[2] + o, q[3] + o);
    }
    (s.into_bytes(), bar.positions.len())
}

fn drag() -> Value {
    json!({"handles": [{"box": {"min": [-1, 0.98, -1], "max": [0.11, 2, 1]},
                        "translation": [0.3, 0, 0.1]}]})
}

async fn open(app: &TestApp, template: &str, free_parts: Option<&str>) -> Value {
    let mut body = json!({"template": template, "method": "arap",
                          "anchors": {"box": {"min": [-1, -1, -1], "max": [1, 0.02, 1]}}});
    if let Some(f) = free_parts {
        body["free_parts"] = json!(f);
    }
    app.session(body).await
}

fn mean_disp(x: &[[f64; 3]], rest: &[[f64; 3]], set: std::ops::Range<usize>) -> [f64; 3] {
    let n = set.len() as f64;
    let mut m = [0.0; 3];
    for v in set {
        for d in 0..3 {
            m[d] += (x[v][d] - rest[v][d]) / n;
        }
    }
    m
}

#[tokio::test]
async fn a_separate_part_follows_by_default_and_stays_with_rest() {
    let app = spawn_app().await;
    let (obj, nb) = two_parts_obj();
    let t = upload(&app, obj, "model/obj", "mirror").await;
    assert_eq!(t["components"], 2);
    assert_eq!(t["vertices"], nb + 8);
    let tid = t["id"].as_str().unwrap().to_string();
    let (_, at_rest) = app
        .get_json(&format!("/v1/templates/{tid}?format=json"))
        .await;
    let rest = positions(&at_rest);
    let cube = nb..nb + 8;

    // follow (the default): the cube moves about as much as the bar's top.
    let s = open(&app, &tid, None).await;
    assert_eq!(s["free_parts"], "follow");
    let id = s["id"].as_str().unwrap();
    let (_, v) = app.move_ok(id, &drag()).await;
    let x = positions(&v);
    let moved = mean_disp(&x, &rest, cube.clone());
    assert!(moved[0] > 0.15 && moved[0] < 0.45, "{moved:?}");
    assert!(v["max_constraint_error"].as_f64().unwrap() < 1e-6, "{v}");
    // It moved rigidly: the cube's main diagonal keeps its length.
    let diag = |p: &[[f64; 3]]| {
        let (a, b) = (p[nb], p[nb + 7]);
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    assert!((diag(&x) - diag(&rest)).abs() < 1e-6);
    // The acknowledged mesh is the answer.
    assert_eq!(app.state(id).await.1, x);

    // rest: the cube stays where it was; the bar's answer is the same.
    let s = open(&app, &tid, Some("rest")).await;
    assert_eq!(s["free_parts"], "rest");
    let id = s["id"].as_str().unwrap();
    let (_, v) = app.move_ok(id, &drag()).await;
    let y = positions(&v);
    assert_eq!(&y[cube.clone()], &rest[cube]);
    assert_eq!(&y[..nb], &x[..nb]);
    let (_, summary) = app.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(summary["free_parts"], "rest");
    app.stop().await;
}

#[tokio::test]
async fn an_unknown_free_parts_value_is_refused_at_its_field() {
    let app = spawn_app().await;
    for (bad, kind) in [
        (json!("stay"), "invalid-value"),
        (json!(true), "invalid-type"),
        (json!(1), "invalid-type"),
    ] {
        let r = app
            .post_json(
                "/v1/sessions",
                &json!({"template": "bar", "free_parts": bad}),
            )
            .await;
        let p = problem(r, 422, kind).await;
        assert_eq!(p["field"], "/free_parts", "{p}");
    }
    app.stop().await;
}
