//! `/metrics` values, not only names. The Prometheus recorder is process-wide,
//! so this file holds a single test: nothing else in this binary moves them.

mod common;

use common::*;
use serde_json::json;

/// The value of the first sample line of `name` whose labels contain every
/// `labels` fragment (0 when absent).
fn sample(text: &str, name: &str, labels: &[&str]) -> f64 {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .filter(|l| {
            l.starts_with(name)
                && l[name.len()..].starts_with(['{', ' '])
                && labels.iter().all(|f| l.contains(f))
        })
        .find_map(|l| l.rsplit(' ').next()?.parse().ok())
        .unwrap_or(0.0)
}

#[tokio::test]
async fn metrics_follow_sessions_factorizations_and_requests() {
    let app = spawn_app().await;
    let metrics = || async { app.get("/metrics").await.text().await.unwrap() };
    let top = json!({"handles": [{"box": {"min": [-1, 0.95, -1], "max": [1, 2, 1]}, "translation": [0.1, 0, 0]}]});
    let s = app
        .session(json!({"template": "bar", "method": "arap", "anchors": {"box": {"min": [-1, -1, -1], "max": [1, 0.05, 1]}}}))
        .await;
    let id = s["id"].as_str().unwrap().to_string();
    let before = metrics().await;
    assert_eq!(sample(&before, "deformd_sessions", &[]), 1.0);
    assert_eq!(sample(&before, "deformd_engine_bytes", &[]), 0.0);
    let f0 = sample(&before, "deformd_factorizations_total", &[]);

    let higher = json!({"handles": [{"box": {"min": [-1, 0.95, -1], "max": [1, 2, 1]}, "translation": [0.2, 0, 0]}]});
    let solves = "deformd_solve_seconds_count";
    let s0 = sample(&before, solves, &["method=\"arap\""]);
    let u0 = sample(&before, "deformd_unchanged_updates_total", &[]);
    app.move_ok(&id, &top).await; // factorizes
    app.move_ok(&id, &higher).await; // reuses the factorization
    app.move_ok(&id, &higher).await; // a repeat: no solve at all
    let after = metrics().await;
    assert_eq!(
        sample(&after, "deformd_factorizations_total", &[]),
        f0 + 1.0
    );
    assert_eq!(sample(&after, solves, &["method=\"arap\""]), s0 + 2.0);
    assert_eq!(
        sample(&after, "deformd_unchanged_updates_total", &[]),
        u0 + 1.0
    );
    let bytes = sample(&after, "deformd_engine_bytes", &[]);
    assert_eq!(bytes, app.service.stats().engine_bytes as f64);
    assert!(bytes > 0.0);
    let route = "route=\"/v1/sessions/{id}/handles\"";
    assert_eq!(
        sample(
            &after,
            "deformd_http_requests_total",
            &[route, "status=\"200\""]
        ),
        3.0,
        "a repeat is a request like any other"
    );
    assert_eq!(
        sample(
            &after,
            "deformd_http_request_duration_seconds_count",
            &[route]
        ),
        3.0
    );

    let r = app
        .client
        .delete(app.at(&format!("/v1/sessions/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let gone = metrics().await;
    assert_eq!(sample(&gone, "deformd_sessions", &[]), 0.0);
    assert_eq!(sample(&gone, "deformd_engine_bytes", &[]), 0.0);
    app.stop().await;
}
