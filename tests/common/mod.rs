//! Test harness: spawn the real router on 127.0.0.1:0 with a oneshot
//! shutdown (like zero2prod's `spawn_app`), plus small HTTP helpers and the
//! path of the test data in `tests/data`.
#![allow(dead_code)]

pub mod binary;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use deformd::api::AppState;
use deformd::config::Config;
use deformd::session::Service;
use serde_json::{json, Value};
use tokio::sync::oneshot;

/// A temporary directory removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> TempDir {
        let d = std::env::temp_dir().join(format!(
            "deformd-test-{tag}-{}",
            uuid::Uuid::new_v4().simple()
        ));
        std::fs::create_dir_all(&d).expect("temp dir");
        TempDir(d)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A running server.
pub struct TestApp {
    pub url: String,
    pub client: reqwest::Client,
    pub service: Arc<Service>,
    shutdown: Option<oneshot::Sender<()>>,
    handle: Option<tokio::task::JoinHandle<()>>,
    _dir: Option<TempDir>,
}

/// The test configuration: defaults, debug routes on, a fresh data dir.
pub fn test_config(dir: &Path) -> Config {
    let d = Config::default();
    Config {
        data_dir: dir.to_path_buf(),
        debug: deformd::config::Debug { routes: true },
        cpu: deformd::config::Cpu {
            max_inflight: 2,
            ..d.cpu.clone()
        },
        ..d
    }
}

/// Spawn with the test configuration in a fresh temporary data dir.
pub async fn spawn_app() -> TestApp {
    spawn_with(|_| {}).await
}

/// Spawn with a tweaked test configuration in a fresh temporary data dir.
pub async fn spawn_with(f: impl FnOnce(&mut Config)) -> TestApp {
    let dir = TempDir::new("app");
    let mut app = spawn_in(dir.path(), f).await;
    app._dir = Some(dir);
    app
}

/// Spawn on an existing data dir (kept after the app stops: restart tests).
pub async fn spawn_in(dir: &Path, f: impl FnOnce(&mut Config)) -> TestApp {
    let mut cfg = test_config(dir);
    f(&mut cfg);
    let service = Service::open(Arc::new(cfg)).expect("open service");
    service.load().await.expect("load");
    service.spawn_sweeper();
    let router = deformd::app(AppState::new(service.clone()));
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = listener.local_addr().expect("addr");
    let (tx, rx) = oneshot::channel::<()>();
    let svc = service.clone();
    let handle = tokio::spawn(async move {
        axum::serve(listener, router)
            .with_graceful_shutdown(async move {
                let _ = rx.await;
                svc.start_draining();
            })
            .await
            .expect("serve");
    });
    TestApp {
        url: format!("http://{addr}"),
        client: reqwest::Client::new(),
        service,
        shutdown: Some(tx),
        handle: Some(handle),
        _dir: None,
    }
}

impl TestApp {
    pub fn at(&self, path: &str) -> String {
        format!("{}{}", self.url, path)
    }

    /// Graceful shutdown: drain, then close the store.
    pub async fn stop(mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(h) = self.handle.take() {
            h.await.expect("server task");
        }
        self.service.close().expect("close store");
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client.get(self.at(path)).send().await.expect("GET")
    }

    pub async fn get_json(&self, path: &str) -> (u16, Value) {
        let r = self.get(path).await;
        let s = r.status().as_u16();
        (s, r.json().await.unwrap_or(Value::Null))
    }

    pub async fn post_json(&self, path: &str, body: &Value) -> reqwest::Response {
        self.client
            .post(self.at(path))
            .json(body)
            .send()
            .await
            .expect("POST")
    }

    /// Open a session; panics unless 201.
    pub async fn session(&self, body: Value) -> Value {
        let r = self.post_json("/v1/sessions", &body).await;
        let status = r.status().as_u16();
        let v: Value = r.json().await.expect("json");
        assert_eq!(status, 201, "create session: {v}");
        v
    }

    /// `PUT /handles` answered as JSON.
    pub async fn put_handles(&self, id: &str, body: &Value) -> reqwest::Response {
        self.client
            .put(self.at(&format!("/v1/sessions/{id}/handles")))
            .header("accept", "application/json")
            .json(body)
            .send()
            .await
            .expect("PUT")
    }

    /// `PUT /handles` expected to succeed; returns (Server-Timing, JSON answer).
    pub async fn move_ok(&self, id: &str, body: &Value) -> (String, Value) {
        let r = self.put_handles(id, body).await;
        let status = r.status().as_u16();
        let timing = header(&r, "server-timing");
        let v: Value = r.json().await.expect("json");
        assert_eq!(status, 200, "PUT handles: {v}");
        (timing, v)
    }

    /// Revision and JSON mesh of a session.
    pub async fn state(&self, id: &str) -> (u64, Vec<[f64; 3]>) {
        let (s, v) = self
            .get_json(&format!("/v1/sessions/{id}/mesh?format=json"))
            .await;
        assert_eq!(s, 200, "{v}");
        (v["revision"].as_u64().expect("revision"), positions(&v))
    }
}

pub fn header(r: &reqwest::Response, name: &str) -> String {
    r.headers()
        .get(name)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string()
}

pub fn positions(v: &Value) -> Vec<[f64; 3]> {
    v["positions"]
        .as_array()
        .expect("positions")
        .iter()
        .map(|p| {
            let a = p.as_array().expect("xyz");
            [
                a[0].as_f64().unwrap(),
                a[1].as_f64().unwrap(),
                a[2].as_f64().unwrap(),
            ]
        })
        .collect()
}

/// Check a problem+json answer; returns its body.
pub async fn problem(r: reqwest::Response, status: u16, kind: &str) -> Value {
    assert_eq!(
        header(&r, "content-type"),
        "application/problem+json",
        "content type of a {} answer",
        r.status()
    );
    let got = r.status().as_u16();
    let v: Value = r.json().await.expect("problem body");
    assert_eq!(got, status, "{v}");
    assert_eq!(v["status"], json!(status), "{v}");
    let t = v["type"].as_str().expect("type");
    assert!(
        t.ends_with(&format!("/problems/{kind}")),
        "type {t} is not {kind}: {v}"
    );
    assert!(v["title"].as_str().is_some_and(|s| !s.is_empty()), "{v}");
    assert!(v["detail"].as_str().is_some_and(|s| !s.is_empty()), "{v}");
    v
}

/// Path of a file of the repository's test data, `tests/data/{rel}`, e.g.
/// `data_path("meshes/bunny.obj")`, `data_path("gltf/Box.glb")`,
/// `data_path("scenarios/bar.json")`.
pub fn data_path(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

/// Upload a file; returns the TemplateSummary.
pub async fn upload(app: &TestApp, bytes: Vec<u8>, content_type: &str, name: &str) -> Value {
    let r = app
        .client
        .post(app.at(&format!("/v1/templates?name={name}")))
        .header("content-type", content_type)
        .body(bytes)
        .send()
        .await
        .expect("upload");
    let status = r.status().as_u16();
    let loc = header(&r, "location");
    let v: Value = r.json().await.expect("json");
    assert_eq!(status, 201, "upload: {v}");
    assert_eq!(loc, format!("/v1/templates/{}", v["id"].as_str().unwrap()));
    v
}

/// Largest distance between corresponding positions.
pub fn max_diff(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max)
}
