//! Every error status of docs/http.md over real HTTP: status, problem+json content
//! type, `type`/`title`/`detail`, `field`/`index`; after each failed request
//! the session's revision and mesh are unchanged.

mod common;

use common::*;
use serde_json::{json, Value};

/// A laplacian session on `bar` with anchors at the bottom and one update
/// applied (revision 1).
async fn session(app: &TestApp) -> String {
    let s = app
        .session(json!({"template": "bar", "method": "laplacian", "anchors": {"box": {"min": [-1, -1, -1], "max": [1, 0.05, 1]}}}))
        .await;
    let id = s["id"].as_str().unwrap().to_string();
    app.move_ok(&id, &json!({"handles": [{"box": {"min": [-1, 0.95, -1], "max": [1, 2, 1]}, "translation": [0.1, 0, 0]}]}))
        .await;
    id
}

fn put(app: &TestApp, id: &str) -> reqwest::RequestBuilder {
    app.client
        .put(app.at(&format!("/v1/sessions/{id}/handles")))
}

#[tokio::test]
async fn invalid_handle_updates_change_nothing() {
    let app = spawn_app().await;
    let id = session(&app).await;
    let before = app.state(&id).await;
    assert_eq!(before.0, 1);
    let n = before.1.len();
    // Vertices well away from the anchored bottom band.
    let free: Vec<usize> = (0..n).filter(|&i| before.1[i][1] > 0.5).take(3).collect();
    let (f0, f1, f2) = (free[0], free[1], free[2]);
    let top = json!({"min": [-1, 0.95, -1], "max": [1, 2, 1]});

    // (body, status, kind, field, index)
    type Case = (Value, u16, &'static str, Option<String>, Option<u64>);
    let cases: Vec<Case> = vec![
        (
            json!({"handles": [{"vertices": [], "translation": [0, 0, 1]}]}),
            422,
            "empty-selection",
            Some("/handles/0/vertices".into()),
            None,
        ),
        (
            json!({"handles": [{"sphere": {"center": [50, 50, 50], "radius": 0.1}, "translation": [0, 0, 1]}]}),
            422,
            "empty-selection",
            Some("/handles/0/sphere".into()),
            None,
        ),
        (
            json!({"handles": [{"box": {"min": [5, 5, 5], "max": [6, 6, 6]}, "translation": [0, 0, 1]}]}),
            422,
            "empty-selection",
            Some("/handles/0/box".into()),
            None,
        ),
        (
            json!({"handles": [{"box": top, "translation": [0, 0, 1]}, {"vertices": [f0, f1, f2, n], "translation": [0, 0, 1]}]}),
            422,
            "index-out-of-range",
            Some("/handles/1/vertices/3".into()),
            Some(n as u64),
        ),
        (
            json!({"handles": [{"vertices": [f0, f1], "positions": [[0, 0, 0]]}]}),
            422,
            "positions-count",
            Some("/handles/0/positions".into()),
            None,
        ),
        (
            json!({"handles": [{"vertices": [f0], "transform": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0]}]}),
            422,
            "non-finite",
            Some("/handles/0/transform".into()),
            None,
        ),
        (
            json!({"handles": [{"vertices": [f0], "translation": [1e39, 0, 0]}]}),
            422,
            "out-of-range",
            Some("/handles/0/translation".into()),
            None,
        ),
        (
            json!({"handles": [{"vertices": [f0], "translation": [0, 0, 1], "transform": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}]}),
            422,
            "ambiguous-target",
            Some("/handles/0".into()),
            None,
        ),
        (
            json!({"handles": [{"vertices": [1]}]}),
            422,
            "missing-target",
            Some("/handles/0".into()),
            None,
        ),
        (
            json!({"handles": [{"vertices": [f0], "box": top, "translation": [0, 0, 1]}]}),
            422,
            "ambiguous-selector",
            Some("/handles/0".into()),
            None,
        ),
        (
            json!({"handles": [{"vertices": [f0], "translation": [0, 0, 1], "speed": 3}]}),
            422,
            "unknown-field",
            Some("/handles/0/speed".into()),
            None,
        ),
        (
            json!({"handles": [{"vertices": [f0], "translation": [0, 0]}]}),
            422,
            "invalid-type",
            Some("/handles/0/translation".into()),
            None,
        ),
        (
            json!({"handles": [{"vertices": [1.5], "translation": [0, 0, 1]}]}),
            422,
            "invalid-type",
            Some("/handles/0/vertices/0".into()),
            None,
        ),
        (
            json!({"handles": [], "weight": -2}),
            422,
            "invalid-value",
            Some("/weight".into()),
            None,
        ),
        (
            json!({"handles": {}}),
            422,
            "invalid-type",
            Some("/handles".into()),
            None,
        ),
        (
            json!({"handels": []}),
            422,
            "unknown-field",
            Some("/handels".into()),
            None,
        ),
        (
            json!({}),
            422,
            "missing-field",
            Some("/handles".into()),
            None,
        ),
        // A handle on an anchored vertex conflicts with the session's anchors.
        (
            json!({"handles": [{"vertices": [0], "translation": [0, 0, 1]}]}),
            409,
            "handle-on-anchor",
            Some("/handles/0".into()),
            Some(0),
        ),
    ];
    for (body, status, kind, field, index) in cases {
        let v = problem(app.put_handles(&id, &body).await, status, kind).await;
        assert_eq!(
            v["field"].as_str().map(str::to_string),
            field,
            "{body} -> {v}"
        );
        assert_eq!(v["index"].as_u64(), index, "{body} -> {v}");
        assert_eq!(app.state(&id).await, before, "{body} changed the session");
    }
    // Vertex 0 must be anchored for the 409 case above to mean anything.
    let (_, rest) = app.get_json("/v1/templates/bar?format=json").await;
    assert!(rest["positions"][0][1].as_f64().unwrap() <= 0.05);

    // 400: not JSON; 422: a number too large for f64 (non-finite).
    let r = put(&app, &id)
        .header("content-type", "application/json")
        .body("{\"handles\": [")
        .send()
        .await
        .unwrap();
    problem(r, 400, "malformed-request").await;
    let r = put(&app, &id)
        .header("content-type", "application/json")
        .body("{\"handles\": [{\"vertices\": [3], \"translation\": [1e999, 0, 0]}]}")
        .send()
        .await
        .unwrap();
    problem(r, 422, "non-finite").await;
    // 415: not JSON at all.
    let r = put(&app, &id)
        .header("content-type", "text/plain")
        .body("{}")
        .send()
        .await
        .unwrap();
    problem(r, 415, "unsupported-media-type").await;
    // 406: an Accept it cannot serve (checked before anything changes).
    let ok = json!({"handles": [{"box": top, "translation": [0.3, 0, 0]}]});
    let r = put(&app, &id)
        .header("accept", "image/png")
        .json(&ok)
        .send()
        .await
        .unwrap();
    problem(r, 406, "not-acceptable").await;
    let r = app
        .client
        .get(app.at(&format!("/v1/sessions/{id}/mesh")))
        .header("accept", "text/html")
        .send()
        .await
        .unwrap();
    problem(r, 406, "not-acceptable").await;
    // 400: a bad ?format= and a malformed If-Match.
    let r = app
        .client
        .put(app.at(&format!("/v1/sessions/{id}/handles?format=obj")))
        .json(&ok)
        .send()
        .await
        .unwrap();
    let v = problem(r, 400, "malformed-request").await;
    assert_eq!(v["field"], "format");
    let r = put(&app, &id)
        .header("if-match", "1")
        .json(&ok)
        .send()
        .await
        .unwrap();
    problem(r, 400, "malformed-request").await;
    // 412: a stale If-Match changes nothing; the current one succeeds.
    let r = put(&app, &id)
        .header("if-match", "\"0\"")
        .json(&ok)
        .send()
        .await
        .unwrap();
    problem(r, 412, "stale-revision").await;
    assert_eq!(app.state(&id).await, before);
    // A weak tag never matches (If-Match compares strongly).
    let r = put(&app, &id)
        .header("if-match", "W/\"1\"")
        .json(&ok)
        .send()
        .await
        .unwrap();
    problem(r, 412, "stale-revision").await;
    assert_eq!(app.state(&id).await, before);
    // A list matches when any of its tags does.
    let r = put(&app, &id)
        .header("if-match", "\"0\", \"1\"")
        .header("accept", "application/json")
        .json(&ok)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(header(&r, "etag"), "\"2\"");
    app.stop().await;
}

#[tokio::test]
async fn invalid_session_creation() {
    let app = spawn_with(|c| {
        c.limits.max_iterations = 50;
        c.limits.max_lse_vertices = 1000;
    })
    .await;
    let cases: Vec<(Value, u16, &str, Option<&str>)> = vec![
        (
            json!({"template": "bar", "method": "lse"}),
            413,
            "mesh-too-large",
            Some("/method"),
        ),
        (
            json!({"template": "nope"}),
            404,
            "template-not-found",
            Some("/template"),
        ),
        (
            json!({"template": "bar", "method": "magic"}),
            422,
            "invalid-value",
            Some("/method"),
        ),
        (
            json!({"template": "bar", "weights": "heavy"}),
            422,
            "invalid-value",
            Some("/weights"),
        ),
        (
            json!({"template": "bar", "iterations": 51}),
            422,
            "invalid-value",
            Some("/iterations"),
        ),
        (
            json!({"template": "bar", "iterations": 0}),
            422,
            "invalid-value",
            Some("/iterations"),
        ),
        (
            json!({"template": "bar", "tolerance": -1}),
            422,
            "invalid-value",
            Some("/tolerance"),
        ),
        (
            json!({"template": "bar", "anchors": {"vertices": []}}),
            422,
            "empty-selection",
            Some("/anchors/vertices"),
        ),
        (
            json!({"template": "bar", "anchors": {"vertices": [0, 99999]}}),
            422,
            "index-out-of-range",
            Some("/anchors/vertices/1"),
        ),
        (
            json!({"template": "bar", "roi": {"sphere": {"center": [9, 9, 9], "radius": 0.1}}}),
            422,
            "empty-selection",
            Some("/roi/sphere"),
        ),
        (
            json!({"template": "bar", "roi": {"sphere": {"center": [0, 0, 0], "radius": -1}}}),
            422,
            "invalid-value",
            Some("/roi/sphere/radius"),
        ),
        (
            json!({"template": "bar", "anchors": {"vertices": [0], "box": {"min": [0, 0, 0], "max": [1, 1, 1]}}}),
            422,
            "ambiguous-selector",
            Some("/anchors"),
        ),
        (
            json!({"template": "bar", "colour": "red"}),
            422,
            "unknown-field",
            Some("/colour"),
        ),
        (
            json!({"method": "arap"}),
            422,
            "missing-field",
            Some("/template"),
        ),
        (json!(["bar"]), 422, "invalid-type", Some("")),
    ];
    for (body, status, kind, field) in cases {
        let v = problem(app.post_json("/v1/sessions", &body).await, status, kind).await;
        assert_eq!(v["field"].as_str(), field, "{body} -> {v}");
    }
    let v = problem(
        app.post_json(
            "/v1/sessions",
            &json!({"template": "bar", "anchors": {"vertices": [0, 99999]}}),
        )
        .await,
        422,
        "index-out-of-range",
    )
    .await;
    assert_eq!(v["index"], 99999);
    let r = app
        .client
        .post(app.at("/v1/sessions"))
        .body("{\"template\": \"bar\"}")
        .send()
        .await
        .unwrap();
    problem(r, 415, "unsupported-media-type").await;
    let r = app
        .client
        .post(app.at("/v1/sessions"))
        .header("content-type", "application/json")
        .body("{template")
        .send()
        .await
        .unwrap();
    problem(r, 400, "malformed-request").await;
    // Nothing was created.
    assert_eq!(app.service.stats().sessions, 0);
    app.stop().await;
}

#[tokio::test]
async fn not_found_forbidden_conflict_and_routing() {
    let app = spawn_app().await;
    let id = session(&app).await;
    let before = app.state(&id).await;
    let missing = "0123456789abcdef0123456789abcdef";
    problem(
        app.get(&format!("/v1/sessions/{missing}")).await,
        404,
        "session-not-found",
    )
    .await;
    problem(
        app.get(&format!("/v1/sessions/{missing}/mesh")).await,
        404,
        "session-not-found",
    )
    .await;
    problem(
        app.put_handles(missing, &json!({"handles": []})).await,
        404,
        "session-not-found",
    )
    .await;
    let r = app
        .client
        .delete(app.at(&format!("/v1/sessions/{missing}")))
        .send()
        .await
        .unwrap();
    problem(r, 404, "session-not-found").await;
    problem(
        app.get("/v1/templates/nope").await,
        404,
        "template-not-found",
    )
    .await;
    problem(app.get("/v2/everything").await, 404, "not-found").await;
    // 405 keeps Allow and becomes a problem.
    let r = app
        .client
        .delete(app.at("/v1/sessions"))
        .send()
        .await
        .unwrap();
    assert!(header(&r, "allow").contains("POST"));
    problem(r, 405, "method-not-allowed").await;
    // 403: built-ins cannot be deleted.
    let r = app
        .client
        .delete(app.at("/v1/templates/bar"))
        .send()
        .await
        .unwrap();
    problem(r, 403, "builtin-template").await;
    // 409: an upload in use by a session.
    let off =
        b"OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n".to_vec();
    let t = upload(&app, off, "model/off", "tet").await;
    let tid = t["id"].as_str().unwrap();
    let s = app
        .session(json!({"template": tid, "method": "laplacian"}))
        .await;
    let r = app
        .client
        .delete(app.at(&format!("/v1/templates/{tid}")))
        .send()
        .await
        .unwrap();
    problem(r, 409, "template-in-use").await;
    assert_eq!(app.get(&format!("/v1/templates/{tid}")).await.status(), 200);
    let r = app
        .client
        .delete(app.at(&format!("/v1/sessions/{}", s["id"].as_str().unwrap())))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let r = app
        .client
        .delete(app.at(&format!("/v1/templates/{tid}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    // A sketch that aligns (the default) needs at least 4 correspondences.
    let sketch = json!({"strokes": [{"points": [[0, 0], [1, 1]]}]});
    for op in ["strokes", "align"] {
        let r = app
            .post_json(&format!("/v1/sessions/{id}/{op}"), &sketch)
            .await;
        let body = problem(r, 422, "too-few-correspondences").await;
        assert_eq!(body["field"], "/correspondences");
    }
    problem(
        app.post_json(&format!("/v1/sessions/{missing}/align"), &sketch)
            .await,
        404,
        "session-not-found",
    )
    .await;
    assert_eq!(app.state(&id).await, before);
    app.stop().await;
}

#[tokio::test]
async fn uploads_over_the_limits_or_unreadable() {
    let app = spawn_with(|c| {
        c.limits.max_body_bytes = 4096;
        c.limits.max_vertices = 100;
    })
    .await;
    let id = session(&app).await;
    let before = app.state(&id).await;
    let big = vec![b'v'; 10_000];
    let r = app
        .client
        .post(app.at("/v1/templates"))
        .header("content-type", "model/obj")
        .body(big)
        .send()
        .await
        .unwrap();
    problem(r, 413, "body-too-large").await;
    // A JSON body over the limit: 413 problem, session unchanged.
    let pad = "x".repeat(5000);
    let r = app
        .put_handles(&id, &json!({"handles": [], "weight": null, "pad": pad}))
        .await;
    problem(r, 413, "body-too-large").await;
    // A mesh over max_vertices (the bar has thousands).
    let mut obj = String::new();
    for i in 0..150 {
        obj.push_str(&format!("v {i} {} 0\n", i % 2));
    }
    for i in 1..149 {
        obj.push_str(&format!("f {} {} {}\n", i, i + 1, i + 2));
    }
    let r = app
        .client
        .post(app.at("/v1/templates"))
        .header("content-type", "model/obj")
        .body(obj)
        .send()
        .await
        .unwrap();
    problem(r, 413, "mesh-too-large").await;
    // 415: an unknown media type; 400: a broken OBJ; 422: degenerate-only geometry.
    let r = app
        .client
        .post(app.at("/v1/templates"))
        .header("content-type", "image/png")
        .body(vec![0u8; 10])
        .send()
        .await
        .unwrap();
    problem(r, 415, "unsupported-media-type").await;
    let r = app
        .client
        .post(app.at("/v1/templates"))
        .header("content-type", "model/obj")
        .body("v 0 0 0\nv 1 0 0\nf 1 2 x\n")
        .send()
        .await
        .unwrap();
    problem(r, 400, "malformed-mesh").await;
    // 422: a coordinate glTF (f32) could not store.
    let r = app
        .client
        .post(app.at("/v1/templates"))
        .header("content-type", "model/off")
        .body("OFF\n3 1 0\n0 0 0\n1e39 0 0\n0 1 0\n3 0 1 2\n")
        .send()
        .await
        .unwrap();
    let p = problem(r, 422, "invalid-mesh").await;
    assert!(p["detail"].as_str().unwrap().contains("f32"), "{p}");
    let r = app
        .client
        .post(app.at("/v1/templates"))
        .header("content-type", "model/off")
        .body("OFF\n3 1 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n")
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    assert_eq!(status, 422, "collinear triangle only");
    problem(r, 422, "invalid-mesh").await;
    let r = app
        .client
        .post(app.at("/v1/templates"))
        .header("content-type", "model/obj")
        .body("")
        .send()
        .await
        .unwrap();
    problem(r, 400, "malformed-request").await;
    assert_eq!(
        app.get_json("/v1/templates").await.1["templates"]
            .as_array()
            .unwrap()
            .len(),
        5
    );
    assert_eq!(app.state(&id).await, before);
    app.stop().await;
}

#[tokio::test]
async fn authentication_when_tokens_are_configured() {
    let app = spawn_with(|c| c.auth_tokens = vec!["s3cret".into(), "other".into()]).await;
    let r = app.get("/v1/templates").await;
    assert!(header(&r, "www-authenticate").starts_with("Bearer"));
    problem(r, 401, "unauthorized").await;
    let r = app
        .client
        .get(app.at("/v1/templates"))
        .header("authorization", "Bearer wrong")
        .send()
        .await
        .unwrap();
    problem(r, 401, "unauthorized").await;
    let r = app
        .client
        .get(app.at("/v1/templates"))
        .header("authorization", "Bearer s3cret")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let r = app
        .client
        .get(app.at("/v1/templates"))
        .header("authorization", "bearer other")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    // Operations endpoints stay open.
    assert_eq!(app.get("/health").await.status(), 200);
    assert_eq!(app.get("/metrics").await.status(), 200);
    app.stop().await;
}

#[tokio::test]
async fn capacity_limits_answer_429_and_503() {
    // Session cap: 429.
    let app = spawn_with(|c| c.sessions.max = 1).await;
    app.session(json!({"template": "bar"})).await;
    let r = app
        .post_json("/v1/sessions", &json!({"template": "bar"}))
        .await;
    assert!(!header(&r, "retry-after").is_empty());
    problem(r, 429, "too-many-sessions").await;
    app.stop().await;

    // What one factorized session on `bar` accounts for.
    let app = spawn_app().await;
    session(&app).await;
    let one = app.service.stats().engine_bytes;
    assert!(one > 0);
    app.stop().await;

    // A budget smaller than one factorization: 413, refused before the
    // factor is allocated, and the session is unchanged.
    let app = spawn_with(|c| c.sessions.memory_budget = 1000).await;
    let s = app
        .session(json!({"template": "bar", "method": "laplacian"}))
        .await;
    let small = s["id"].as_str().unwrap();
    let before = app.state(small).await;
    let r = app
        .put_handles(
            small,
            &json!({"handles": [{"vertices": [5], "translation": [0, 0, 0.1]}]}),
        )
        .await;
    let p = problem(r, 413, "factorization-too-large").await;
    assert_eq!(p["field"], "/handles");
    assert_eq!(app.state(small).await, before);
    assert_eq!(app.service.stats().engine_bytes, 0);
    app.stop().await;

    // Room for one session: the second one's first move evicts the first,
    // which is idle; the first one's next move rebuilds it (and evicts the
    // second). The budget holds throughout.
    let budget = one * 3 / 2;
    let app = spawn_with(|c| c.sessions.memory_budget = budget).await;
    let a = session(&app).await;
    let b = app
        .session(json!({"template": "bar", "method": "laplacian"}))
        .await;
    let b = b["id"].as_str().unwrap();
    let (_, v) = app
        .move_ok(
            b,
            &json!({"handles": [{"vertices": [5], "translation": [0, 0, 0.1]}]}),
        )
        .await;
    assert_eq!(v["refactorized"], true);
    assert_eq!(app.service.stats().evictions, 1);
    assert!(app.service.stats().engine_bytes <= budget);
    let (_, v) = app
        .move_ok(&a, &json!({"handles": [{"box": {"min": [-1, 0.95, -1], "max": [1, 2, 1]}, "translation": [0.2, 0, 0]}]}))
        .await;
    assert_eq!(v["refactorized"], true);
    assert_eq!(app.service.stats().evictions, 2);
    assert!(app.service.stats().engine_bytes <= budget);
    app.stop().await;

    // CPU pool full and no queue: 503 busy with Retry-After.
    let app = spawn_with(|c| {
        c.cpu.max_inflight = 1;
        c.cpu.max_queue = 0;
        c.cpu.retry_after_s = 3;
    })
    .await;
    let id = session(&app).await;
    let before = app.state(&id).await;
    let hold = {
        let client = app.client.clone();
        let url = app.at("/debug/hold?ms=1500");
        tokio::spawn(async move { client.post(url).send().await.unwrap().status().as_u16() })
    };
    for _ in 0..200 {
        let (_, v) = app.get_json("/debug/cpu").await;
        if v["in_use"] == 1 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    }
    let r = app.put_handles(&id, &json!({"handles": []})).await;
    assert_eq!(header(&r, "retry-after"), "3");
    problem(r, 503, "busy").await;
    assert_eq!(hold.await.unwrap(), 200);
    assert_eq!(app.state(&id).await, before);
    app.stop().await;
}

#[tokio::test]
async fn panics_and_timeouts_answer_problems_and_the_server_lives_on() {
    let app =
        spawn_with(|c| c.limits.request_timeout = std::time::Duration::from_millis(200)).await;
    let r = app
        .client
        .post(app.at("/debug/panic"))
        .send()
        .await
        .unwrap();
    problem(r, 500, "internal").await;
    let (s, v) = app.get_json("/health").await;
    assert_eq!((s, v), (200, json!({"status": "ok"})));
    // Past the request timeout (200 ms + grace): 503 timeout problem.
    let r = app
        .client
        .post(app.at("/debug/hold?ms=3000"))
        .send()
        .await
        .unwrap();
    problem(r, 503, "timeout").await;
    assert_eq!(app.get("/health").await.status(), 200);
    app.stop().await;
}

/// LSE reproduces (linearised) similarities exactly, so a part held by a
/// single vertex can still scale and turn freely: the system is singular.
/// That is a 422 pointing at the handles, and the session stays as it was.
#[tokio::test]
async fn underconstrained_lse_is_unsolvable_and_changes_nothing() {
    let app = spawn_app().await;
    let s = app
        .session(json!({"template": "bar", "method": "lse", "anchors": {"vertices": [0]}}))
        .await;
    let id = s["id"].as_str().unwrap().to_string();
    let before = app.state(&id).await;
    let r = app.put_handles(&id, &json!({"handles": []})).await;
    let p = problem(r, 422, "unsolvable").await;
    assert_eq!(p["field"], "/handles");
    assert!(p["detail"].as_str().unwrap().contains("non-collinear"));
    assert_eq!(app.state(&id).await, before);
}

/// Compressed or quantized geometry is refused with a 422 naming the
/// extension; nothing is stored.
#[tokio::test]
async fn unsupported_gltf_extensions_are_named() {
    let app = spawn_app().await;
    let path = data_path("gltf/TriangleWithoutIndices.gltf");
    let base: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    let (_, before) = app.get_json("/v1/templates").await;
    for ext in [
        "KHR_draco_mesh_compression",
        "KHR_mesh_quantization",
        "EXT_meshopt_compression",
    ] {
        let mut doc = base.clone();
        doc["extensionsUsed"] = json!([ext]);
        doc["extensionsRequired"] = json!([ext]);
        let r = app
            .client
            .post(app.at("/v1/templates?name=compressed"))
            .header("content-type", "model/gltf+json")
            .body(serde_json::to_vec(&doc).unwrap())
            .send()
            .await
            .unwrap();
        let p = problem(r, 422, "unsupported-mesh").await;
        assert!(p["detail"].as_str().unwrap().contains(ext), "{p}");
    }
    let (_, after) = app.get_json("/v1/templates").await;
    assert_eq!(before, after);
}

/// With a roi, everything outside it stays at rest: a handle there is a 409.
#[tokio::test]
async fn a_handle_outside_the_roi_conflicts() {
    let app = spawn_app().await;
    let s = app
        .session(json!({"template": "bar", "method": "laplacian", "roi": {"box": {"min": [-1, 0.5, -1], "max": [1, 2, 1]}}}))
        .await;
    let id = s["id"].as_str().unwrap().to_string();
    let before = app.state(&id).await;
    let outside = (0..before.1.len()).find(|&v| before.1[v][1] < 0.1).unwrap();
    let inside = (0..before.1.len()).find(|&v| before.1[v][1] > 0.9).unwrap();
    let r = app
        .put_handles(
            &id,
            &json!({"handles": [{"vertices": [inside], "translation": [0.1, 0, 0]}, {"vertices": [inside, outside], "translation": [0.1, 0, 0]}]}),
        )
        .await;
    let p = problem(r, 409, "handle-outside-roi").await;
    assert_eq!(p["field"], "/handles/1");
    assert_eq!(p["index"], outside as u64);
    assert_eq!(app.state(&id).await, before);
}

/// The deadline counts from arrival: a body that trickles in past the
/// request timeout is answered 503 "timeout", and the update is not applied
/// afterwards either.
#[tokio::test]
async fn a_slow_body_times_out_and_changes_nothing() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let app =
        spawn_with(|c| c.limits.request_timeout = std::time::Duration::from_millis(300)).await;
    let id = session(&app).await;
    let before = app.state(&id).await;
    let body = serde_json::to_vec(
        &json!({"handles": [{"box": {"min": [-1, 0.95, -1], "max": [1, 2, 1]}, "translation": [0.3, 0, 0]}]}),
    )
    .unwrap();
    let addr = app.url.trim_start_matches("http://").to_string();
    let mut tcp = tokio::net::TcpStream::connect(&addr).await.unwrap();
    let head = format!(
        "PUT /v1/sessions/{id}/handles?format=json HTTP/1.1\r\nhost: {addr}\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n",
        body.len()
    );
    tcp.write_all(head.as_bytes()).await.unwrap();
    tcp.write_all(&body[..10]).await.unwrap();
    // Past the 300 ms timeout but within its 500 ms grace.
    tokio::time::sleep(std::time::Duration::from_millis(450)).await;
    tcp.write_all(&body[10..]).await.unwrap();
    let mut answer = String::new();
    tcp.read_to_string(&mut answer).await.unwrap();
    assert!(answer.starts_with("HTTP/1.1 503"), "{answer}");
    assert!(answer.contains("/problems/timeout"), "{answer}");
    tokio::time::sleep(std::time::Duration::from_millis(500)).await;
    assert_eq!(app.state(&id).await, before);
}

/// Concurrent first solves cannot each spend the same free budget: with room
/// for two sessions, six sessions factorizing at once leave at most two
/// holding engine state (the others answered 503, or served after evicting
/// an idle one), and the total within the budget.
#[tokio::test]
async fn the_factor_budget_holds_under_concurrency() {
    let app = spawn_app().await;
    session(&app).await;
    let one = app.service.stats().engine_bytes;
    app.stop().await;

    let budget = one * 5 / 2;
    let app = spawn_with(|c| {
        c.sessions.memory_budget = budget;
        c.cpu.max_inflight = 8;
    })
    .await;
    let mut ids = Vec::new();
    for _ in 0..6 {
        let s = app
            .session(json!({"template": "bar", "method": "laplacian", "anchors": {"box": {"min": [-1, -1, -1], "max": [1, 0.05, 1]}}}))
            .await;
        ids.push(s["id"].as_str().unwrap().to_string());
    }
    let body = json!({"handles": [{"box": {"min": [-1, 0.95, -1], "max": [1, 2, 1]}, "translation": [0.1, 0, 0]}]});
    let answers = futures_statuses(&app, &ids, &body).await;
    let ok = answers.iter().filter(|&&s| s == 200).count();
    assert!(ok >= 1, "{answers:?}");
    assert!(answers.iter().all(|&s| s == 200 || s == 503), "{answers:?}");
    let stats = app.service.stats();
    assert!(stats.engine_bytes <= budget);
    assert!((1..=2).contains(&stats.live_sessions), "{stats:?}");
    assert_eq!(
        ok as u64,
        stats.live_sessions as u64 + stats.evictions,
        "{answers:?} {stats:?}"
    );
}

async fn futures_statuses(app: &TestApp, ids: &[String], body: &Value) -> Vec<u16> {
    let handles: Vec<_> = ids
        .iter()
        .map(|id| {
            let req = app
                .client
                .put(app.at(&format!("/v1/sessions/{id}/handles?format=json")))
                .json(body);
            tokio::spawn(async move { req.send().await.unwrap().status().as_u16() })
        })
        .collect();
    let mut out = Vec::new();
    for h in handles {
        out.push(h.await.unwrap());
    }
    out
}

#[tokio::test]
async fn an_lse_fit_in_an_oblique_view_is_refused_at_the_view() {
    let app = spawn_app().await;
    let s = app
        .session(json!({"template": "bar", "method": "lse", "anchors": {"box": {"min": [-1, -1, -1], "max": [1, 0.05, 1]}}}))
        .await;
    let id = s["id"].as_str().unwrap().to_string();
    let before = app.state(&id).await;
    let sketch = json!({
        "view": {"type": "orthographic", "eye": [2, -3, 1], "target": [0, 0.5, 0], "up": [0, 0, 1]},
        "strokes": [{"points": [[0, 0], [0.5, 0.5], [0, 1]]}],
        "correspondences": [{"stroke": 0, "point": [0.5, 0.5], "vertex": 100}],
        "align": false,
        "fit": "lse"
    });
    let body = problem(
        app.post_json(&format!("/v1/sessions/{id}/strokes"), &sketch)
            .await,
        422,
        "unsupported-view",
    )
    .await;
    assert_eq!(body["field"], "/view");
    assert_eq!(app.state(&id).await, before);
    // The same sketch in a plane view is served.
    let plane = json!({"view": {"type": "plane", "plane": "xz"}, "strokes": sketch["strokes"],
        "correspondences": sketch["correspondences"], "align": false, "fit": "lse"});
    let r = app
        .post_json(&format!("/v1/sessions/{id}/strokes"), &plane)
        .await;
    assert_eq!(r.status(), 200);
    app.stop().await;
}
