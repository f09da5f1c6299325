//! The in-process server the HTTP benches measure: the real router on
//! 127.0.0.1:0 over a temporary data directory, and a client.

use std::path::PathBuf;
use std::sync::Arc;

use deformd::api::AppState;
use deformd::config::Config;
use deformd::session::Service;
use tokio::sync::oneshot;

/// Failures of a bench: setup, transport or a failed check.
pub type BenchResult<T> = Result<T, String>;

/// A temporary data directory, removed on drop.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The in-process server and a client talking to it.
pub struct Server {
    pub url: String,
    pub client: reqwest::Client,
    pub service: Arc<Service>,
    shutdown: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<()>>,
    _dir: TempDir,
}

impl Server {
    /// Serve on 127.0.0.1:0 with the default configuration and a temporary
    /// data directory named after the bench.
    pub async fn start(name: &str) -> BenchResult<Server> {
        let dir = TempDir(std::env::temp_dir().join(format!(
            "deformd-bench-{name}-{}",
            uuid::Uuid::new_v4().simple()
        )));
        std::fs::create_dir_all(&dir.0).map_err(|e| format!("temp dir: {e}"))?;
        let cfg = Config {
            data_dir: dir.0.clone(),
            ..Config::default()
        };
        let service = Service::open(Arc::new(cfg)).map_err(|e| format!("open service: {e}"))?;
        service.load().await.map_err(|e| format!("load: {e}"))?;
        let router = deformd::app(AppState::new(service.clone()));
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .map_err(|e| format!("bind: {e}"))?;
        let addr = listener.local_addr().map_err(|e| format!("addr: {e}"))?;
        let (tx, rx) = oneshot::channel::<()>();
        let svc = service.clone();
        let task = tokio::spawn(async move {
            let served = axum::serve(listener, router)
                .with_graceful_shutdown(async move {
                    let _ = rx.await;
                    svc.start_draining();
                })
                .await;
            if let Err(e) = served {
                eprintln!("serve: {e}");
            }
        });
        let client = reqwest::Client::builder()
            .no_proxy()
            .build()
            .map_err(|e| format!("client: {e}"))?;
        Ok(Server {
            url: format!("http://{addr}"),
            client,
            service,
            shutdown: Some(tx),
            task: Some(task),
            _dir: dir,
        })
    }

    pub async fn stop(mut self) -> BenchResult<()> {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.task.take() {
            t.await.map_err(|e| format!("server task: {e}"))?;
        }
        self.service.close().map_err(|e| format!("close: {e}"))
    }

    pub fn at(&self, path: &str) -> String {
        format!("{}{}", self.url, path)
    }
}
