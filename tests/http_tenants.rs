//! Tenants over real HTTP. With `auth_tokens`, a token sees only what it
//! uploaded or opened, plus the built-in templates: every `/v1` route answers
//! another token's template or session with the same 404 problem as an id
//! that does not exist, and leaves it unchanged. Ownership survives a restart
//! (whether a token is configured plain or as `sha256:`), the store holds
//! token digests only, `/metrics` is open or behind a token by
//! configuration, and without tokens everything is visible as before.
mod common;

use std::collections::BTreeSet;
use std::path::Path;

use common::*;
use deformd::config::Config;
use reqwest::Method;
use serde_json::{json, Value};

/// Tenant A, configured as a plain token.
const A: &str = "alpha-token-7d1e";
/// `printf %s alpha-token-7d1e | sha256sum`
const A_SHA256: &str = "b13eee4cebcec0416dab5fc3997385ee2bb7bafe6586d781d1a57180e36320e0";
/// Tenant B, configured by its digest.
const B: &str = "bravo-token-92c4";
/// `printf %s bravo-token-92c4 | sha256sum`
const B_SHA256: &str = "e253b833c74ff6b7529b86c3537edadc2b224cfd82f31937f32cd07c52fe4d92";

/// A plain, B as `sha256:`.
fn tenants(c: &mut Config) {
    c.auth_tokens = vec![A.into(), format!("sha256:{B_SHA256}")];
}

/// The same two tenants, configured the other way round.
fn tenants_swapped(c: &mut Config) {
    c.auth_tokens = vec![format!("sha256:{}", A_SHA256.to_uppercase()), B.into()];
}

/// One request as `token` (none: no Authorization header).
async fn call(
    app: &TestApp,
    token: Option<&str>,
    method: Method,
    path: &str,
    body: Option<&Value>,
    headers: &[(&str, &str)],
) -> reqwest::Response {
    let mut r = app.client.request(method, app.at(path));
    if let Some(t) = token {
        r = r.bearer_auth(t);
    }
    for (k, v) in headers {
        r = r.header(*k, *v);
    }
    if let Some(b) = body {
        r = r.json(b);
    }
    r.send().await.expect("request")
}

async fn json_as(
    app: &TestApp,
    token: &str,
    method: Method,
    path: &str,
    body: Option<&Value>,
) -> (u16, Value) {
    let r = call(app, Some(token), method, path, body, &[]).await;
    let s = r.status().as_u16();
    (s, r.json().await.unwrap_or(Value::Null))
}

async fn upload_as(app: &TestApp, token: &str, name: &str) -> String {
    let r = app
        .client
        .post(app.at(&format!("/v1/templates?name={name}")))
        .bearer_auth(token)
        .header("content-type", "model/obj")
        .body(std::fs::read(data_path("meshes/bar.obj")).unwrap())
        .send()
        .await
        .unwrap();
    let s = r.status().as_u16();
    let v: Value = r.json().await.unwrap();
    assert_eq!(s, 201, "upload: {v}");
    v["id"].as_str().unwrap().to_string()
}

async fn open_as(app: &TestApp, token: &str, body: Value) -> String {
    let (s, v) = json_as(app, token, Method::POST, "/v1/sessions", Some(&body)).await;
    assert_eq!(s, 201, "open: {v}");
    v["id"].as_str().unwrap().to_string()
}

/// An ARAP session on the uploaded bar (long axis +Z, z from 0 to 1), its
/// bottom end anchored.
fn bar_session(template: &str) -> Value {
    json!({"template": template, "method": "arap", "iterations": 5,
           "anchors": {"box": {"min": [-1, -1, -0.01], "max": [1, 1, 0.05]}}})
}

/// Move the bar's top end along +X.
fn bar_handles(dx: f64) -> Value {
    json!({"handles": [{"name": "top", "box": {"min": [-1, -1, 0.95], "max": [1, 1, 1.01]},
                        "translation": [dx, 0, 0]}]})
}

/// The README's cylinder sketch: six stroke points tied to vertices of its two sides.
fn cylinder_sketch() -> Value {
    json!({
        "view": {"type": "plane", "plane": "xy"},
        "strokes": [{"points": [[-0.25, 0], [0.25, 0], [0.3, 0.5], [0.45, 1], [-0.05, 1], [-0.2, 0.5]],
                     "closed": true}],
        "correspondences": [
            {"stroke": 0, "point": [-0.25, 0], "vertex": 32},   {"stroke": 0, "point": [0.25, 0], "vertex": 0},
            {"stroke": 0, "point": [0.3, 0.5], "vertex": 1280}, {"stroke": 0, "point": [0.45, 1], "vertex": 2560},
            {"stroke": 0, "point": [-0.05, 1], "vertex": 2592}, {"stroke": 0, "point": [-0.2, 0.5], "vertex": 1312}]
    })
}

fn strokes_body() -> Value {
    let mut b = cylinder_sketch();
    b["align"] = json!(false);
    b["fit"] = json!("gradient");
    b
}

/// Ids of a template list, built-ins apart.
fn listed(v: &Value) -> (BTreeSet<String>, BTreeSet<String>) {
    let mut builtin = BTreeSet::new();
    let mut uploads = BTreeSet::new();
    for t in v["templates"].as_array().expect("templates") {
        let id = t["id"].as_str().unwrap().to_string();
        if t["builtin"].as_bool().unwrap() {
            builtin.insert(id);
        } else {
            uploads.insert(id);
        }
    }
    (builtin, uploads)
}

async fn list_as(app: &TestApp, token: &str) -> (BTreeSet<String>, BTreeSet<String>) {
    let (s, v) = json_as(app, token, Method::GET, "/v1/templates", None).await;
    assert_eq!(s, 200, "{v}");
    listed(&v)
}

fn builtins() -> BTreeSet<String> {
    deformd::mesh::templates::BUILTIN_IDS
        .iter()
        .map(|s| s.to_string())
        .collect()
}

/// What a tenant owns, and how it looks: changed by nobody else.
#[derive(Debug, Clone, PartialEq)]
struct Owned {
    template: String,
    /// Session on the upload (handles moved) and on the cylinder (sketch fitted).
    bar: String,
    cylinder: String,
}

/// Everything observable of `o` as its owner: template bytes, summaries,
/// revisions and positions.
async fn observe(app: &TestApp, token: &str, o: &Owned) -> Vec<Value> {
    let r = call(
        app,
        Some(token),
        Method::GET,
        &format!("/v1/templates/{}", o.template),
        None,
        &[],
    )
    .await;
    assert_eq!(r.status(), 200);
    let glb = r.bytes().await.unwrap();
    let mut out = vec![
        json!(glb.len()),
        json!(glb.iter().map(|&b| b as u64).sum::<u64>()),
    ];
    let (_, tj) = json_as(
        app,
        token,
        Method::GET,
        &format!("/v1/templates/{}?format=json", o.template),
        None,
    )
    .await;
    out.push(tj);
    for s in [&o.bar, &o.cylinder] {
        let (st, summary) =
            json_as(app, token, Method::GET, &format!("/v1/sessions/{s}"), None).await;
        assert_eq!(st, 200, "{summary}");
        let (st, mesh) = json_as(
            app,
            token,
            Method::GET,
            &format!("/v1/sessions/{s}/mesh?format=json"),
            None,
        )
        .await;
        assert_eq!(st, 200, "{mesh}");
        out.push(summary);
        out.push(json!({"revision": mesh["revision"], "positions": mesh["positions"]}));
    }
    out
}

/// A template and two changed sessions of `token`.
async fn make_owned(app: &TestApp, token: &str) -> Owned {
    let template = upload_as(app, token, "mine").await;
    let bar = open_as(app, token, bar_session(&template)).await;
    let r = call(
        app,
        Some(token),
        Method::PUT,
        &format!("/v1/sessions/{bar}/handles"),
        Some(&bar_handles(0.2)),
        &[("accept", "application/json")],
    )
    .await;
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
    let cylinder = open_as(
        app,
        token,
        json!({"template": "cylinder", "method": "arap"}),
    )
    .await;
    let r = call(
        app,
        Some(token),
        Method::POST,
        &format!("/v1/sessions/{cylinder}/strokes?format=json"),
        Some(&strokes_body()),
        &[],
    )
    .await;
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
    Owned {
        template,
        bar,
        cylinder,
    }
}

/// One request on an id: method, path with `{id}`, body, headers, the
/// problem kind of an unknown id, and the route (router path) it exercises.
struct Probe {
    method: Method,
    path: &'static str,
    body: Option<Value>,
    headers: Vec<(&'static str, &'static str)>,
    kind: &'static str,
    route: &'static str,
}

fn probe(
    method: Method,
    path: &'static str,
    body: Option<Value>,
    kind: &'static str,
    route: &'static str,
) -> Probe {
    Probe {
        method,
        path,
        body,
        headers: vec![],
        kind,
        route,
    }
}

/// Every request that names a template or session, on both kinds of id.
fn template_probes() -> Vec<Probe> {
    let t = "template-not-found";
    vec![
        probe(
            Method::GET,
            "/v1/templates/{id}",
            None,
            t,
            "/v1/templates/{id}",
        ),
        probe(
            Method::GET,
            "/v1/templates/{id}?format=json",
            None,
            t,
            "/v1/templates/{id}",
        ),
        probe(
            Method::DELETE,
            "/v1/templates/{id}",
            None,
            t,
            "/v1/templates/{id}",
        ),
        // Opening a session on it: the template is at fault.
        probe(
            Method::POST,
            "/v1/sessions",
            Some(json!({"template": "{id}", "method": "arap"})),
            t,
            "/v1/sessions",
        ),
    ]
}

fn session_probes() -> Vec<Probe> {
    let s = "session-not-found";
    let mut v = vec![
        probe(
            Method::GET,
            "/v1/sessions/{id}",
            None,
            s,
            "/v1/sessions/{id}",
        ),
        probe(
            Method::GET,
            "/v1/sessions/{id}/mesh",
            None,
            s,
            "/v1/sessions/{id}/mesh",
        ),
        probe(
            Method::GET,
            "/v1/sessions/{id}/mesh?format=json",
            None,
            s,
            "/v1/sessions/{id}/mesh",
        ),
        probe(
            Method::PUT,
            "/v1/sessions/{id}/handles",
            Some(bar_handles(0.5)),
            s,
            "/v1/sessions/{id}/handles",
        ),
        probe(
            Method::POST,
            "/v1/sessions/{id}/align",
            Some(cylinder_sketch()),
            s,
            "/v1/sessions/{id}/align",
        ),
        probe(
            Method::POST,
            "/v1/sessions/{id}/strokes",
            Some(strokes_body()),
            s,
            "/v1/sessions/{id}/strokes",
        ),
        probe(
            Method::DELETE,
            "/v1/sessions/{id}",
            None,
            s,
            "/v1/sessions/{id}",
        ),
    ];
    // A revision precondition or a cached copy does not tell a foreign
    // session apart either.
    let mut p = probe(
        Method::GET,
        "/v1/sessions/{id}/mesh",
        None,
        s,
        "/v1/sessions/{id}/mesh",
    );
    p.headers = vec![("if-none-match", "\"1\"")];
    v.push(p);
    let mut p = probe(
        Method::PUT,
        "/v1/sessions/{id}/handles",
        Some(bar_handles(0.5)),
        s,
        "/v1/sessions/{id}/handles",
    );
    p.headers = vec![("if-match", "\"1\"")];
    v.push(p);
    v
}

/// `p` on `id` as `token`: its problem body, with `id` written as `{id}`.
async fn refused(app: &TestApp, token: &str, p: &Probe, id: &str) -> Value {
    let path = p.path.replace("{id}", id);
    let body = p.body.as_ref().map(|b| {
        let s = serde_json::to_string(b).unwrap().replace("{id}", id);
        serde_json::from_str::<Value>(&s).unwrap()
    });
    let r = call(
        app,
        Some(token),
        p.method.clone(),
        &path,
        body.as_ref(),
        &p.headers,
    )
    .await;
    let v = problem(r, 404, p.kind).await;
    let text = serde_json::to_string(&v).unwrap().replace(id, "{id}");
    serde_json::from_str(&text).unwrap()
}

/// `(METHOD, path)` of every `/v1` route in the router (src/api/mod.rs).
fn v1_routes() -> BTreeSet<(String, String)> {
    let src = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/api/mod.rs"))
        .unwrap();
    let mut out = BTreeSet::new();
    for chunk in src.split(".route(").skip(1) {
        // The call's text: up to its closing parenthesis.
        let mut depth = 1;
        let end = chunk
            .char_indices()
            .find(|&(_, c)| {
                match c {
                    '(' => depth += 1,
                    ')' => depth -= 1,
                    _ => {}
                }
                depth == 0
            })
            .map(|(i, _)| i)
            .unwrap();
        let call = &chunk[..end];
        let path = call.split('"').nth(1).unwrap();
        if !path.starts_with("/v1") {
            continue;
        }
        for m in ["get", "post", "put", "delete", "patch"] {
            if call.contains(&format!("{m}(routes::")) {
                out.insert((m.to_uppercase(), path.to_string()));
            }
        }
    }
    assert!(out.len() >= 11, "router parse found only {out:?}");
    out
}

/// The acceptance test: B finds nothing of A's on any route, exactly as for
/// an unknown id, and A's state is unchanged afterwards; lists are disjoint
/// and the built-ins are everyone's.
#[tokio::test]
async fn another_tenant_finds_nothing_on_any_route() {
    let app = spawn_with(tenants).await;
    let a = make_owned(&app, A).await;
    let before = observe(&app, A, &a).await;
    let a_list = list_as(&app, A).await;
    assert_eq!(a_list, (builtins(), BTreeSet::from([a.template.clone()])));

    // B's own things, on the built-in and on its own upload: the bodies of
    // the probes are valid, so a 404 below is the owner's doing.
    let b_template = upload_as(&app, B, "theirs").await;
    let b_bar = open_as(&app, B, bar_session(&b_template)).await;
    let b_cyl = open_as(&app, B, json!({"template": "cylinder", "method": "arap"})).await;
    for (path, body) in [
        (
            format!("/v1/sessions/{b_cyl}/align?format=json"),
            cylinder_sketch(),
        ),
        (
            format!("/v1/sessions/{b_cyl}/strokes?format=json"),
            strokes_body(),
        ),
        (
            format!("/v1/sessions/{b_bar}/handles?format=json"),
            bar_handles(0.5),
        ),
    ] {
        let method = if path.contains("handles") {
            Method::PUT
        } else {
            Method::POST
        };
        let r = call(&app, Some(B), method, &path, Some(&body), &[]).await;
        assert_eq!(r.status(), 200, "{path}: {}", r.text().await.unwrap());
    }
    let b_list = list_as(&app, B).await;
    assert_eq!(b_list, (builtins(), BTreeSet::from([b_template.clone()])));
    assert!(a_list.1.is_disjoint(&b_list.1));

    // Every route that names an id, and opening a session on a template.
    let unknown = uuid::Uuid::new_v4().simple().to_string();
    let mut covered = BTreeSet::from([
        // Listing (above) and uploading (make_owned) name no id.
        ("GET".to_string(), "/v1/templates".to_string()),
        ("POST".to_string(), "/v1/templates".to_string()),
    ]);
    let probes: Vec<(Probe, &str)> = template_probes()
        .into_iter()
        .map(|p| (p, a.template.as_str()))
        .chain(session_probes().into_iter().map(|p| (p, a.bar.as_str())))
        .chain(
            session_probes()
                .into_iter()
                .map(|p| (p, a.cylinder.as_str())),
        )
        .collect();
    for (p, foreign) in &probes {
        let got = refused(&app, B, p, foreign).await;
        let want = refused(&app, B, p, &unknown).await;
        assert_eq!(
            got, want,
            "{} {} on A's id answers unlike an unknown id",
            p.method, p.path
        );
        if p.path == "/v1/sessions" {
            assert_eq!(got["field"], "/template", "{got}");
        }
        covered.insert((p.method.to_string(), p.route.to_string()));
    }
    assert_eq!(covered, v1_routes(), "every /v1 route is probed");

    // A is untouched: template bytes, summaries, revisions, positions, list.
    assert_eq!(observe(&app, A, &a).await, before);
    assert_eq!(list_as(&app, A).await, a_list);
    // And the other way round: A finds nothing of B's.
    for p in session_probes().iter().filter(|p| p.method == Method::GET) {
        refused(&app, A, p, &b_bar).await;
    }
    refused(&app, A, &template_probes()[0], &b_template).await;

    // Built-ins: both read them, neither deletes them (403 as without auth).
    for t in [A, B] {
        let r = call(&app, Some(t), Method::GET, "/v1/templates/bar", None, &[]).await;
        assert_eq!(r.status(), 200);
        let r = call(
            &app,
            Some(t),
            Method::DELETE,
            "/v1/templates/bar",
            None,
            &[],
        )
        .await;
        problem(r, 403, "builtin-template").await;
    }
    // The owner still deletes its own (sessions first).
    for s in [&a.bar, &a.cylinder] {
        let r = call(
            &app,
            Some(A),
            Method::DELETE,
            &format!("/v1/sessions/{s}"),
            None,
            &[],
        )
        .await;
        assert_eq!(r.status(), 204);
    }
    let r = call(
        &app,
        Some(A),
        Method::DELETE,
        &format!("/v1/templates/{}", a.template),
        None,
        &[],
    )
    .await;
    assert_eq!(r.status(), 204);
    assert_eq!(list_as(&app, A).await, (builtins(), BTreeSet::new()));
    assert_eq!(list_as(&app, B).await, b_list);
    app.stop().await;
}

/// Ownership is stored: after a restart on the same data dir, with the
/// tokens configured the other way round (plain ↔ `sha256:`), each tenant
/// still has exactly its own. The store file holds the digests, never a token.
#[tokio::test]
async fn ownership_survives_a_restart_and_the_store_keeps_digests_only() {
    let dir = TempDir::new("tenants");
    let app = spawn_in(dir.path(), tenants).await;
    let a = make_owned(&app, A).await;
    let b = make_owned(&app, B).await;
    let a_seen = observe(&app, A, &a).await;
    let b_seen = observe(&app, B, &b).await;
    app.stop().await;

    let bytes = std::fs::read(dir.path().join("deformd.redb")).unwrap();
    let has = |needle: &str| bytes.windows(needle.len()).any(|w| w == needle.as_bytes());
    assert!(
        has(A_SHA256) && has(B_SHA256),
        "the owners are stored as digests"
    );
    assert!(!has(A) && !has(B), "a raw token is in the store file");

    for configure in [tenants, tenants_swapped] {
        let app = spawn_in(dir.path(), configure).await;
        assert_eq!(observe(&app, A, &a).await, a_seen);
        assert_eq!(observe(&app, B, &b).await, b_seen);
        assert_eq!(
            list_as(&app, A).await,
            (builtins(), BTreeSet::from([a.template.clone()]))
        );
        assert_eq!(
            list_as(&app, B).await,
            (builtins(), BTreeSet::from([b.template.clone()]))
        );
        for p in session_probes().iter().filter(|p| p.method == Method::GET) {
            refused(&app, B, p, &a.bar).await;
            refused(&app, A, p, &b.cylinder).await;
        }
        refused(&app, B, &template_probes()[0], &a.template).await;
        app.stop().await;
    }

    // With authentication off (local use) everything is visible again, as
    // without tenants.
    let app = spawn_in(dir.path(), |_| {}).await;
    let (s, v) = app.get_json("/v1/templates").await;
    assert_eq!(s, 200);
    assert_eq!(
        listed(&v).1,
        BTreeSet::from([a.template.clone(), b.template.clone()])
    );
    assert_eq!(
        app.get(&format!("/v1/sessions/{}", b.bar)).await.status(),
        200
    );
    app.stop().await;
}

/// What was made with authentication off is owned by nobody: once tokens
/// are configured no tenant sees it.
#[tokio::test]
async fn what_nobody_owns_is_hidden_once_tokens_are_set() {
    let dir = TempDir::new("nobody");
    let app = spawn_in(dir.path(), |_| {}).await;
    let t = upload(
        &app,
        std::fs::read(data_path("meshes/bar.obj")).unwrap(),
        "model/obj",
        "old",
    )
    .await;
    let t = t["id"].as_str().unwrap().to_string();
    let s = app.session(bar_session(&t)).await;
    let s = s["id"].as_str().unwrap().to_string();
    app.stop().await;

    let bytes = std::fs::read(dir.path().join("deformd.redb")).unwrap();
    assert!(
        !bytes.windows(7).any(|w| w == b"\"owner\""),
        "no owner written without tokens"
    );

    let app = spawn_in(dir.path(), tenants).await;
    for token in [A, B] {
        assert_eq!(list_as(&app, token).await, (builtins(), BTreeSet::new()));
        refused(&app, token, &template_probes()[0], &t).await;
        refused(&app, token, &session_probes()[0], &s).await;
    }
    app.stop().await;
}

/// `/metrics` is open by default and needs a token with `metrics_auth`;
/// `/health` and `/ready` are always open. Metrics name no tenant or id.
#[tokio::test]
async fn metrics_open_or_behind_a_token() {
    let app = spawn_with(tenants).await;
    let a = make_owned(&app, A).await;
    for path in ["/health", "/ready", "/metrics"] {
        assert_eq!(app.get(path).await.status(), 200, "{path}");
    }
    let text = app.get("/metrics").await.text().await.unwrap();
    assert!(text.contains("deformd_http_requests_total"), "{text}");
    for secret in [
        A,
        A_SHA256,
        a.template.as_str(),
        a.bar.as_str(),
        a.cylinder.as_str(),
    ] {
        assert!(!text.contains(secret), "metrics name {secret}");
    }
    app.stop().await;

    let app = spawn_with(|c| {
        tenants(c);
        c.metrics_auth = true;
    })
    .await;
    for path in ["/health", "/ready"] {
        assert_eq!(app.get(path).await.status(), 200, "{path}");
    }
    let r = app.get("/metrics").await;
    assert!(header(&r, "www-authenticate").starts_with("Bearer"));
    problem(r, 401, "unauthorized").await;
    let r = call(
        &app,
        Some("not-a-token"),
        Method::GET,
        "/metrics",
        None,
        &[],
    )
    .await;
    problem(r, 401, "unauthorized").await;
    // A digest is not a token.
    let r = call(&app, Some(B_SHA256), Method::GET, "/metrics", None, &[]).await;
    problem(r, 401, "unauthorized").await;
    for t in [A, B] {
        let r = call(&app, Some(t), Method::GET, "/metrics", None, &[]).await;
        assert_eq!(r.status(), 200);
        assert!(r.text().await.unwrap().contains("deformd_"));
    }
    app.stop().await;
}

/// B's token authenticates although only its digest is configured; the
/// digest itself, or A's token in another case, does not.
#[tokio::test]
async fn a_sha256_entry_authenticates_its_token_only() {
    let app = spawn_with(tenants).await;
    for (token, status) in [
        (B, 200),
        (A, 200),
        (B_SHA256, 401),
        (format!("sha256:{B_SHA256}").as_str(), 401),
        ("ALPHA-TOKEN-7D1E", 401),
        ("", 401),
    ] {
        let r = call(&app, Some(token), Method::GET, "/v1/templates", None, &[]).await;
        assert_eq!(r.status().as_u16(), status, "token {token:?}");
        if status == 401 {
            problem(r, 401, "unauthorized").await;
        }
    }
    app.stop().await;
}

/// Without tokens: no Authorization needed, any given is ignored, and every
/// client sees every upload and session.
#[tokio::test]
async fn without_tokens_everything_is_shared() {
    let app = spawn_app().await;
    let t = upload(
        &app,
        std::fs::read(data_path("meshes/bar.obj")).unwrap(),
        "model/obj",
        "shared",
    )
    .await;
    let t = t["id"].as_str().unwrap().to_string();
    let s = open_as(&app, A, bar_session(&t)).await;
    let r = call(
        &app,
        Some(B),
        Method::PUT,
        &format!("/v1/sessions/{s}/handles"),
        Some(&bar_handles(0.1)),
        &[("accept", "application/json")],
    )
    .await;
    assert_eq!(r.status(), 200);
    let (rev, _) = app.state(&s).await;
    assert_eq!(rev, 1);
    let (st, v) = app.get_json("/v1/templates").await;
    assert_eq!(st, 200);
    assert_eq!(listed(&v), (builtins(), BTreeSet::from([t.clone()])));
    assert_eq!(list_as(&app, B).await, listed(&v));
    let r = call(
        &app,
        None,
        Method::DELETE,
        &format!("/v1/sessions/{s}"),
        None,
        &[],
    )
    .await;
    assert_eq!(r.status(), 204);
    let r = call(
        &app,
        Some(A),
        Method::DELETE,
        &format!("/v1/templates/{t}"),
        None,
        &[],
    )
    .await;
    assert_eq!(r.status(), 204);
    app.stop().await;
}
