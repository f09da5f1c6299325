//! Operations over real HTTP: readiness, metrics, concurrency (per-session
//! order, sessions in parallel), persistence across a restart, idle expiry,
//! graceful shutdown, and the `deformd` binary itself.

mod common;
use common::binary::{deformd, listening_addr, start, wait_ready};

use std::process::Command;
use std::sync::Arc;
use std::time::Duration;

use common::*;
use deformd::api::AppState;
use deformd::session::Service;
use serde_json::{json, Value};

fn top_box() -> Value {
    json!({"min": [-1, 0.95, -1], "max": [1, 2, 1]})
}

async fn laplacian_session(app: &TestApp) -> String {
    let s = app
        .session(json!({"template": "bar", "method": "laplacian", "anchors": {"box": {"min": [-1, -1, -1], "max": [1, 0.05, 1]}}}))
        .await;
    s["id"].as_str().unwrap().to_string()
}

#[tokio::test]
async fn health_readiness_and_metrics() {
    let app = spawn_app().await;
    assert_eq!(
        app.get_json("/health").await,
        (200, json!({"status": "ok"}))
    );
    assert_eq!(app.get_json("/ready").await, (200, json!({"status": "ok"})));
    let id = laplacian_session(&app).await;
    app.move_ok(
        &id,
        &json!({"handles": [{"box": top_box(), "translation": [0.1, 0, 0]}]}),
    )
    .await;
    let r = app.get("/metrics").await;
    assert_eq!(r.status(), 200);
    assert!(header(&r, "content-type").starts_with("text/plain"));
    let text = r.text().await.unwrap();
    for needle in [
        "deformd_http_requests_total{",
        "route=\"/v1/sessions/{id}/handles\"",
        "status=\"200\"",
        "deformd_http_request_duration_seconds_bucket{",
        "deformd_factorizations_total",
        "deformd_engine_bytes",
        "deformd_sessions",
        "deformd_solve_seconds",
    ] {
        assert!(
            text.contains(needle),
            "{needle} missing from /metrics:\n{text}"
        );
    }
    // Draining: readiness turns 503 (problem), liveness stays 200.
    app.service.start_draining();
    problem(app.get("/ready").await, 503, "unavailable").await;
    assert_eq!(app.get("/health").await.status(), 200);
    app.stop().await;
}

#[tokio::test]
async fn not_ready_while_starting() {
    let dir = TempDir::new("starting");
    let service = Service::open(Arc::new(test_config(dir.path()))).unwrap();
    let router = deformd::app(AppState::new(service.clone()));
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let server = tokio::spawn(async move { axum::serve(listener, router).await.unwrap() });
    let c = reqwest::Client::new();
    problem(
        c.get(format!("{url}/ready")).send().await.unwrap(),
        503,
        "unavailable",
    )
    .await;
    let r = c.get(format!("{url}/v1/templates")).send().await.unwrap();
    assert!(!header(&r, "retry-after").is_empty());
    problem(r, 503, "starting").await;
    service.load().await.unwrap();
    assert_eq!(
        c.get(format!("{url}/ready")).send().await.unwrap().status(),
        200
    );
    server.abort();
    let _ = server.await;
    service.close().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_clients_keep_per_session_order() {
    let app = Arc::new(spawn_app().await);
    let (_, rest) = app.get_json("/v1/templates/bar?format=json").await;
    let rest = Arc::new(positions(&rest));
    let top: Arc<Vec<usize>> = Arc::new((0..rest.len()).filter(|&i| rest[i][1] >= 0.95).collect());

    // 8 sessions x 10 sequential updates each, all sessions at once.
    let mut tasks = Vec::new();
    for s in 0..8 {
        let app = app.clone();
        let (rest, top) = (rest.clone(), top.clone());
        tasks.push(tokio::spawn(async move {
            let id = laplacian_session(&app).await;
            for k in 1..=10u64 {
                let dx = 0.01 * (s * 10 + k as usize) as f64;
                let (_, v) = app
                    .move_ok(
                        &id,
                        &json!({"handles": [{"box": top_box(), "translation": [dx, 0, 0]}]}),
                    )
                    .await;
                assert_eq!(v["revision"], k, "session {s}");
                let p = positions(&v);
                for &i in top.iter() {
                    assert!((p[i][0] - rest[i][0] - dx).abs() < 1e-9);
                }
            }
            id
        }));
    }
    for t in tasks {
        let id = t.await.unwrap();
        assert_eq!(app.state(&id).await.0, 10);
    }

    // 16 concurrent updates on one session, one at a time: each is applied
    // (answering its own solve) or, superseded by a newer one while it waited,
    // answered 409 and not applied. Nothing acknowledged is lost or doubled.
    let id = Arc::new(laplacian_session(&app).await);
    let mut tasks = Vec::new();
    for k in 0..16 {
        let (app, id, rest, top) = (app.clone(), id.clone(), rest.clone(), top.clone());
        tasks.push(tokio::spawn(async move {
            let dz = 0.005 * (k + 1) as f64;
            let r = app
                .put_handles(
                    &id,
                    &json!({"handles": [{"box": top_box(), "translation": [0, 0, dz]}]}),
                )
                .await;
            let status = r.status().as_u16();
            let v: Value = r.json().await.unwrap();
            if status == 409 {
                assert!(v["type"].as_str().unwrap().ends_with("/superseded"), "{v}");
                return None;
            }
            assert_eq!(status, 200, "{v}");
            let p = positions(&v);
            for &i in top.iter() {
                assert!((p[i][2] - rest[i][2] - dz).abs() < 1e-9);
            }
            Some(v["revision"].as_u64().unwrap())
        }));
    }
    let mut revs = Vec::new();
    for t in tasks {
        revs.extend(t.await.unwrap());
    }
    revs.sort_unstable();
    let applied = revs.len() as u64;
    assert!(applied >= 1);
    assert_eq!(
        revs,
        (1..=applied).collect::<Vec<_>>(),
        "no lost or duplicated update"
    );
    assert_eq!(app.state(&id).await.0, applied);
    let app = Arc::try_unwrap(app).ok().expect("no clone left");
    app.stop().await;
}

#[tokio::test]
async fn sessions_and_uploads_survive_a_restart() {
    let dir = TempDir::new("restart");
    let app = spawn_in(dir.path(), |_| {}).await;
    let off =
        b"OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n".to_vec();
    let tet = upload(&app, off, "model/off", "tet").await;
    let s = app
        .session(json!({"template": "bar", "method": "arap", "iterations": 3, "anchors": {"box": {"min": [-1, -1, -1], "max": [1, 0.05, 1]}}}))
        .await;
    let id = s["id"].as_str().unwrap().to_string();
    app.move_ok(
        &id,
        &json!({"handles": [{"name": "top", "box": top_box(), "translation": [0.2, 0, 0]}]}),
    )
    .await;
    let (_, v) = app
        .move_ok(
            &id,
            &json!({"handles": [{"name": "top", "box": top_box(), "translation": [0.3, 0, 0.1]}]}),
        )
        .await;
    let acknowledged = positions(&v);
    let (_, summary) = app.get_json(&format!("/v1/sessions/{id}")).await;
    let deleted = laplacian_session(&app).await;
    let r = app
        .client
        .delete(app.at(&format!("/v1/sessions/{deleted}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    app.stop().await;

    let app = spawn_in(dir.path(), |_| {}).await;
    let (st, again) = app.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(st, 200);
    assert_eq!(again, summary, "summary survives the restart");
    let (rev, p) = app.state(&id).await;
    assert_eq!(rev, 2);
    assert_eq!(
        p, acknowledged,
        "positions are exactly what was acknowledged"
    );
    assert_eq!(
        app.get(&format!("/v1/sessions/{deleted}")).await.status(),
        404
    );
    let (_, list) = app.get_json("/v1/templates").await;
    let back = list["templates"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["id"] == tet["id"])
        .cloned();
    assert_eq!(back, Some(tet.clone()));
    // The session works on: rebuilt (refactorized) from its record.
    let (_, v) = app
        .move_ok(
            &id,
            &json!({"handles": [{"box": top_box(), "translation": [0.1, 0, 0]}]}),
        )
        .await;
    assert_eq!(v["revision"], 3);
    assert_eq!(v["refactorized"], true);
    assert!(v["max_constraint_error"].as_f64().unwrap() < 1e-9);
    app.stop().await;

    // ARAP continues from the acknowledged positions: the same three moves on
    // a server that never restarted give the same answer.
    let twin = spawn_app().await;
    let s = twin
        .session(json!({"template": "bar", "method": "arap", "iterations": 3, "anchors": {"box": {"min": [-1, -1, -1], "max": [1, 0.05, 1]}}}))
        .await;
    let tid = s["id"].as_str().unwrap().to_string();
    for t in [[0.2, 0.0, 0.0], [0.3, 0.0, 0.1]] {
        twin.move_ok(
            &tid,
            &json!({"handles": [{"name": "top", "box": top_box(), "translation": t}]}),
        )
        .await;
    }
    let (_, w) = twin
        .move_ok(
            &tid,
            &json!({"handles": [{"box": top_box(), "translation": [0.1, 0, 0]}]}),
        )
        .await;
    assert!(max_diff(&positions(&v), &positions(&w)) < 1e-12);
    twin.stop().await;
}

#[tokio::test]
async fn idle_sessions_expire() {
    let app = spawn_with(|c| c.sessions.ttl = Duration::from_millis(400)).await;
    let idle = laplacian_session(&app).await;
    let busy = laplacian_session(&app).await;
    for _ in 0..12 {
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert_eq!(app.get(&format!("/v1/sessions/{busy}")).await.status(), 200);
    }
    problem(
        app.get(&format!("/v1/sessions/{idle}")).await,
        404,
        "session-not-found",
    )
    .await;
    assert_eq!(app.service.stats().sessions, 1);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn graceful_shutdown_drains_in_flight_requests() {
    let app = spawn_app().await;
    let hold = {
        let client = app.client.clone();
        let url = app.at("/debug/hold?ms=400");
        tokio::spawn(async move { client.post(url).send().await.map(|r| r.status().as_u16()) })
    };
    for _ in 0..200 {
        if app.service.cpu_stats().in_use == 1 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let url = app.url.clone();
    let t0 = std::time::Instant::now();
    app.stop().await;
    assert!(
        t0.elapsed() >= Duration::from_millis(200),
        "stop waited for the request"
    );
    assert_eq!(
        hold.await.unwrap().unwrap(),
        200,
        "the in-flight request completed"
    );
    assert!(
        reqwest::get(format!("{url}/health")).await.is_err(),
        "no longer accepting"
    );
}

#[test]
fn binary_serves_and_exits_zero_on_sigterm() {
    let dir = TempDir::new("bin");
    let mut cmd = deformd(dir.path());
    cmd.env("DEFORMD_LOG_FORMAT", "json");
    let mut child = cmd.spawn().expect("spawn deformd");
    let addr = listening_addr(&mut child);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let c = reqwest::Client::new();
        let h: Value = c
            .get(format!("http://{addr}/health"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert_eq!(h, json!({"status": "ok"}));
        let mut ready = false;
        for _ in 0..200 {
            if c.get(format!("http://{addr}/ready"))
                .send()
                .await
                .unwrap()
                .status()
                == 200
            {
                ready = true;
                break;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        assert!(ready);
        let r = c
            .post(format!("http://{addr}/v1/sessions"))
            .json(&json!({"template": "bar", "method": "laplacian"}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
    });
    let st = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0), "graceful exit");
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    let logs: Vec<Value> = err
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    assert!(!logs.is_empty(), "JSON logs on stderr: {err}");
    assert!(
        logs.iter()
            .any(|l| l["span"]["method"] == "POST" && l["span"]["status"] == 201),
        "a request span with status: {err}"
    );
    assert!(dir.path().join("deformd.redb").exists());
}

#[test]
fn binary_refuses_to_start_with_one_line() {
    // Port taken.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let dir = TempDir::new("bin-fail");
    let child = deformd(dir.path())
        .env("DEFORMD_BIND", taken.local_addr().unwrap().to_string())
        .spawn()
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert_ne!(out.status.code(), Some(0));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("cannot listen"), "{err}");
    // Bad config value.
    let child = deformd(dir.path())
        .env("DEFORMD_LIMITS__MAX_BODY_BYTES", "lots")
        .spawn()
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&out.stderr).trim().lines().count(),
        1
    );
    // Unreadable store.
    let bad = TempDir::new("bin-bad-store");
    std::fs::write(bad.path().join("deformd.redb"), vec![7u8; 4096]).unwrap();
    let child = deformd(bad.path()).spawn().unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(3));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("store") && err.trim().lines().count() == 1,
        "{err}"
    );
    // A config file given with --config.
    let file = dir.path().join("c.toml");
    std::fs::write(&file, "log_format = \"yaml\"\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_deformd"))
        .arg("--config")
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("log_format"));
}

/// Answers are gzipped only for clients that ask, and only when enabled.
#[tokio::test]
async fn gzip_when_asked_and_enabled() {
    async fn get_glb(app: &TestApp, gzip: bool) -> (String, Vec<u8>) {
        let mut r = app.client.get(app.at("/v1/templates/bar"));
        if gzip {
            r = r.header("accept-encoding", "gzip");
        }
        let r = r.send().await.unwrap();
        assert_eq!(r.status().as_u16(), 200);
        let enc = header(&r, "content-encoding");
        (enc, r.bytes().await.unwrap().to_vec())
    }
    let app = spawn_app().await;
    let (enc, plain) = get_glb(&app, false).await;
    assert_eq!(enc, "");
    assert_eq!(&plain[..4], b"glTF");
    let (enc, zipped) = get_glb(&app, true).await;
    assert_eq!(enc, "gzip");
    assert_eq!(&zipped[..2], &[0x1f, 0x8b], "gzip magic");
    assert!(zipped.len() < plain.len());

    let off = spawn_with(|c| c.compression = false).await;
    let (enc, body) = get_glb(&off, true).await;
    assert_eq!(enc, "");
    assert_eq!(body, plain);
}

/// Acknowledged updates survive a crash: kill -9 the binary right after a
/// run of acknowledged updates; the restarted server has the last revision
/// and exactly its positions.
#[test]
fn acknowledged_updates_survive_sigkill() {
    let dir = TempDir::new("sigkill");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let c = reqwest::Client::new();
    let (mut child, url) = start(deformd(dir.path()));
    let (id, last) = rt.block_on(async {
        wait_ready(&c, &url).await;
        let s: Value = c
            .post(format!("{url}/v1/sessions"))
            .json(&json!({"template": "bar", "method": "arap", "iterations": 2, "anchors": {"box": {"min": [-1, -1, -1], "max": [1, 0.05, 1]}}}))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let id = s["id"].as_str().unwrap().to_string();
        let mut last = Value::Null;
        for k in 1..=5 {
            let r = c
                .put(format!("{url}/v1/sessions/{id}/handles?format=json"))
                .json(&json!({"handles": [{"box": top_box(), "translation": [0.05 * k as f64, 0, 0]}]}))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), 200);
            last = r.json().await.unwrap();
        }
        (id, last)
    });
    child.kill().unwrap(); // SIGKILL: no drain, no flush
    child.wait().unwrap();

    let (mut child, url) = start(deformd(dir.path()));
    rt.block_on(async {
        wait_ready(&c, &url).await;
        let v: Value = c
            .get(format!("{url}/v1/sessions/{id}/mesh?format=json"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert_eq!(v["revision"], 5);
        assert_eq!(positions(&v), positions(&last));
    });
    child.kill().unwrap();
    child.wait().unwrap();
}
