//! The memory budget and load shedding over HTTP: eviction of idle
//! sessions' engine state (rebuilt transparently, with the same answer),
//! 503 only when eviction cannot make room, refusals at once when the
//! expected wait is too long or a session's queue is full, and superseded
//! moves. Every refusal carries its problem body (and Retry-After where it
//! is a 503) and changes nothing.

use std::time::Duration;

use deformd::session::Tenant;

use serde_json::{json, Value};

mod common;
use common::*;

fn top(dx: f64) -> Value {
    json!({"handles": [{"name": "top", "box": {"min": [-10, 0.8, -10], "max": [10, 10, 10]}, "translation": [dx, 0, 0]}]})
}

/// A session on `template` (`bar`, or an uploaded spot: y from -0.74 to
/// 0.95), its bottom anchored; `top` moves what lies above y = 0.8.
fn spec(template: &str, method: &str) -> Value {
    let below = if template == "bar" { 0.2 } else { -0.4 };
    json!({"template": template, "method": method, "iterations": 10,
           "anchors": {"box": {"min": [-10, -10, -10], "max": [10, below, 10]}}})
}

/// Upload spot (2,930 vertices); its template id.
async fn spot(app: &TestApp) -> String {
    let bytes = std::fs::read(data_path("meshes/spot.obj")).unwrap();
    upload(app, bytes, "model/obj", "spot").await["id"]
        .as_str()
        .unwrap()
        .to_string()
}

async fn open(app: &TestApp, template: &str, method: &str) -> String {
    app.session(spec(template, method)).await["id"]
        .as_str()
        .unwrap()
        .to_string()
}

async fn metric(app: &TestApp, name: &str) -> f64 {
    let text = app.get("/metrics").await.text().await.unwrap();
    text.lines()
        .find(|l| l.starts_with(name) && l[name.len()..].starts_with(' '))
        .and_then(|l| l.rsplit(' ').next())
        .map_or(0.0, |v| v.parse().unwrap())
}

/// Wait until the CPU pool reports `n` slots in use.
async fn until_in_use(app: &TestApp, n: u64) {
    for _ in 0..400 {
        let (_, v) = app.get_json("/debug/cpu").await;
        if v["in_use"] == n {
            return;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    panic!("the CPU pool never had {n} slots in use");
}

/// Wait until `n` requests wait for a CPU slot.
async fn until_cpu_waiting(app: &TestApp, n: u64) {
    for _ in 0..400 {
        let (_, v) = app.get_json("/debug/cpu").await;
        if v["waiting"] == n {
            return;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    panic!("never {n} requests waiting for the CPU");
}

/// Wait until `n` changes wait for session `id`.
async fn until_session_waiting(app: &TestApp, id: &str, n: usize) {
    let (slot, _) = app.service.session(id, &Tenant(None)).unwrap();
    for _ in 0..400 {
        if slot.queue.waiting() == n {
            return;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    panic!("never {n} changes waiting for the session");
}

/// Hold a CPU slot for `ms` in the background; yields the status.
fn hold(app: &TestApp, ms: u64) -> tokio::task::JoinHandle<u16> {
    let req = app.client.post(app.at(&format!("/debug/hold?ms={ms}")));
    tokio::spawn(async move { req.send().await.unwrap().status().as_u16() })
}

fn put_later(
    app: &TestApp,
    id: &str,
    body: Value,
) -> tokio::task::JoinHandle<(u16, String, Value)> {
    let req = app
        .client
        .put(app.at(&format!("/v1/sessions/{id}/handles?format=json")))
        .json(&body);
    tokio::spawn(async move {
        let r = req.send().await.unwrap();
        let status = r.status().as_u16();
        let retry = header(&r, "retry-after");
        (status, retry, r.json().await.unwrap())
    })
}

/// What one moved spot ARAP session accounts for.
async fn one_session_bytes() -> u64 {
    let app = spawn_app().await;
    let t = spot(&app).await;
    let id = open(&app, &t, "arap").await;
    app.move_ok(&id, &top(0.1)).await;
    let one = app.service.stats().engine_bytes;
    app.stop().await;
    assert!(one > 0);
    one
}

#[tokio::test]
async fn an_evicted_session_is_rebuilt_with_the_answer_it_would_have_given() {
    let one = one_session_bytes().await;
    // Room for one session's engine state, not two.
    let budget = one * 3 / 2;
    let app = spawn_with(|c| c.sessions.memory_budget = budget).await;
    let t = spot(&app).await;
    let x = open(&app, &t, "arap").await;
    let y = open(&app, &t, "arap").await;

    let (_, vx1) = app.move_ok(&x, &top(0.1)).await;
    assert_eq!(vx1["refactorized"], true);
    // y's factorization does not fit beside x's: x, idle, is evicted.
    let (_, vy1) = app.move_ok(&y, &top(0.1)).await;
    assert_eq!(vy1["refactorized"], true);
    assert_eq!(app.service.stats().evictions as f64, 1.0);
    assert_eq!(app.service.stats().live_sessions, 1);
    assert!(app.service.stats().engine_bytes <= budget);
    // x's record stayed: reading it needs no engine state.
    let (rev, _) = app.state(&x).await;
    assert_eq!(rev, 1);
    // x's next move rebuilds it (evicting y) and continues from its
    // acknowledged positions.
    let (_, vx2) = app.move_ok(&x, &top(0.25)).await;
    assert_eq!(vx2["refactorized"], true);
    assert_eq!(vx2["revision"], 2);
    assert_eq!(app.service.stats().evictions as f64, 2.0);
    assert!(app.service.stats().engine_bytes <= budget);
    assert!(metric(&app, "deformd_evictions_total").await >= 2.0);
    app.stop().await;

    // The same two moves on a session that was never evicted.
    let reference = spawn_app().await;
    let t = spot(&reference).await;
    let z = open(&reference, &t, "arap").await;
    let (_, vz1) = reference.move_ok(&z, &top(0.1)).await;
    let (_, vz2) = reference.move_ok(&z, &top(0.25)).await;
    assert_eq!(vz2["refactorized"], false);
    reference.stop().await;
    assert!(max_diff(&positions(&vx1), &positions(&vz1)) <= 1e-12);
    let d = max_diff(&positions(&vx2), &positions(&vz2));
    assert!(d <= 1e-9, "rebuilt answer differs by {d}");
    assert_eq!(vx2["energy"], vz2["energy"]);
}

#[tokio::test]
async fn without_an_idle_session_to_evict_a_new_factorization_waits() {
    let one = one_session_bytes().await;
    let app = spawn_with(|c| {
        c.sessions.memory_budget = one * 3 / 2;
        c.cpu.max_inflight = 2;
        c.limits.max_iterations = 400;
    })
    .await;
    let t = spot(&app).await;
    // A long solve keeps `busy` locked (and its engine state in use).
    let mut long = spec(&t, "arap");
    long["iterations"] = json!(400);
    long["tolerance"] = json!(0.0);
    let busy = app.session(long).await["id"].as_str().unwrap().to_string();
    app.move_ok(&busy, &top(0.05)).await;
    let running = put_later(&app, &busy, top(0.3));
    until_in_use(&app, 1).await;

    let other = open(&app, &t, "arap").await;
    let before = app.state(&other).await;
    let r = app.put_handles(&other, &top(0.1)).await;
    assert!(!header(&r, "retry-after").is_empty());
    problem(r, 503, "factor-budget").await;
    assert_eq!(app.state(&other).await, before);
    assert_eq!(app.service.stats().evictions as f64, 0.0);

    // Once the long solve ends its session is idle, and evicted for `other`.
    let (status, _, v) = running.await.unwrap();
    assert_eq!(status, 200, "{v}");
    let (_, v) = app.move_ok(&other, &top(0.1)).await;
    assert_eq!(v["refactorized"], true);
    assert_eq!(app.service.stats().evictions as f64, 1.0);
    app.stop().await;
}

#[tokio::test]
async fn a_waiting_move_is_superseded_by_the_next_one() {
    let app = spawn_with(|c| c.cpu.max_inflight = 1).await;
    let id = open(&app, "bar", "laplacian").await;
    let held = hold(&app, 1500);
    until_in_use(&app, 1).await;
    // m1 takes the session and waits for the CPU; m2 waits for the session.
    let m1 = put_later(&app, &id, top(0.1));
    until_cpu_waiting(&app, 1).await;
    let m2 = put_later(&app, &id, top(0.2));
    until_session_waiting(&app, &id, 1).await;
    let m3 = put_later(&app, &id, top(0.3));
    let (s2, _, p2) = m2.await.unwrap();
    // Superseded at once: answered while the CPU is still held, m1 unsolved.
    assert!(!held.is_finished() && !m1.is_finished(), "m2 waited");
    assert_eq!(s2, 409, "{p2}");
    assert_eq!(
        p2["type"].as_str().unwrap().rsplit('/').next(),
        Some("superseded")
    );
    assert_eq!(p2["status"], 409);
    let (s1, _, v1) = m1.await.unwrap();
    let (s3, _, v3) = m3.await.unwrap();
    assert_eq!((s1, s3), (200, 200), "{v1} {v3}");
    assert_eq!(held.await.unwrap(), 200);
    // m2 was never applied: two revisions, the last one m3's.
    assert_eq!(v1["revision"], 1);
    assert_eq!(v3["revision"], 2);
    let (_, summary) = app.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(summary["revision"], 2);
    app.stop().await;
}

#[tokio::test]
async fn a_request_that_would_wait_too_long_is_refused_at_once() {
    let app = spawn_with(|c| {
        c.cpu.max_inflight = 1;
        c.cpu.max_wait = Duration::from_millis(30);
        c.cpu.retry_after_s = 2;
    })
    .await;
    let id = open(&app, "bar", "laplacian").await;
    let before = app.state(&id).await;
    // Teach the pool that jobs take long (its mean weighs the newest job by
    // 1/8: two 400 ms jobs bring it above 90 ms), then keep its slot busy.
    for _ in 0..2 {
        assert_eq!(hold(&app, 400).await.unwrap(), 200);
    }
    let held = hold(&app, 1500);
    until_in_use(&app, 1).await;
    let r = app.put_handles(&id, &top(0.1)).await;
    // Refused without waiting: the slot is still held.
    assert!(!held.is_finished(), "the refusal waited for the slot");
    assert_eq!(header(&r, "retry-after"), "2");
    problem(r, 503, "busy").await;
    assert_eq!(held.await.unwrap(), 200);
    assert_eq!(app.state(&id).await, before);
    // The load is gone: the same move is served.
    let (_, v) = app.move_ok(&id, &top(0.1)).await;
    assert_eq!(v["revision"], 1);
    app.stop().await;
}

#[tokio::test]
async fn a_full_session_queue_refuses_more_changes() {
    let app = spawn_with(|c| {
        c.cpu.max_inflight = 1;
        c.sessions.max_waiting = 1;
    })
    .await;
    let id = app
        .session(json!({"template": "cylinder", "method": "arap"}))
        .await["id"]
        .as_str()
        .unwrap()
        .to_string();
    // A sketch update that clears the (absent) strokes: a change of its own.
    let clear = json!({"strokes": [], "align": false});
    let post = |body: &Value| {
        let req = app
            .client
            .post(app.at(&format!("/v1/sessions/{id}/strokes?format=json")))
            .json(body);
        tokio::spawn(async move { req.send().await.unwrap().status().as_u16() })
    };
    let held = hold(&app, 1500);
    until_in_use(&app, 1).await;
    let a1 = post(&clear); // takes the session, waits for the CPU
    until_cpu_waiting(&app, 1).await;
    let a2 = post(&clear); // waits for the session: the queue is full
    until_session_waiting(&app, &id, 1).await;
    let r = app
        .client
        .post(app.at(&format!("/v1/sessions/{id}/strokes?format=json")))
        .json(&clear)
        .send()
        .await
        .unwrap();
    assert!(!header(&r, "retry-after").is_empty());
    problem(r, 503, "busy").await;
    assert_eq!(held.await.unwrap(), 200);
    let (s1, s2) = (a1.await.unwrap(), a2.await.unwrap());
    assert_ne!(s1, 503);
    assert_ne!(s2, 503);
    app.stop().await;
}

/// Many more clients than the service can serve: moves are answered 200,
/// 409 `superseded` or 503 `busy` (with Retry-After), each session's revision
/// counts exactly its 200s, and the service serves again once the load drops.
#[tokio::test]
async fn overload_is_shed_and_nothing_acknowledged_is_lost() {
    let app = spawn_with(|c| {
        c.cpu.max_inflight = 1;
        c.cpu.max_queue = 4;
        c.cpu.max_wait = Duration::from_millis(200);
    })
    .await;
    let t = spot(&app).await;
    let mut ids = Vec::new();
    for _ in 0..4 {
        ids.push(open(&app, &t, "arap").await);
    }
    let mut tasks = Vec::new();
    for round in 0..6 {
        for (k, id) in ids.iter().enumerate() {
            for c in 0..4 {
                let dx = 0.01 * (round * 16 + k * 4 + c + 1) as f64;
                tasks.push((k, put_later(&app, id, top(dx))));
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let mut ok = vec![0u64; ids.len()];
    let (mut superseded, mut busy) = (0, 0);
    for (k, t) in tasks {
        let (status, retry, body) = t.await.unwrap();
        let kind = body["type"]
            .as_str()
            .unwrap_or("")
            .rsplit('/')
            .next()
            .unwrap_or("")
            .to_string();
        match status {
            200 => ok[k] += 1,
            409 => {
                assert_eq!(kind, "superseded", "{body}");
                superseded += 1;
            }
            503 => {
                assert_eq!(kind, "busy", "{body}");
                assert!(!retry.is_empty(), "503 without Retry-After");
                busy += 1;
            }
            s => panic!("unexpected {s}: {body}"),
        }
    }
    assert!(busy > 0, "no 503 under overload");
    assert!(superseded > 0, "no superseded move under overload");
    for (k, id) in ids.iter().enumerate() {
        let (rev, _) = app.state(id).await;
        assert_eq!(rev, ok[k], "session {k}: revision vs acknowledged moves");
    }
    // Recovered: one more move per session is served.
    for id in &ids {
        let (_, v) = app.move_ok(id, &top(0.5)).await;
        assert!(v["revision"].as_u64().unwrap() >= 1);
    }
    app.stop().await;
}
