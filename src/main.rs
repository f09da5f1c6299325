//! The `deformd` binary: config → telemetry → store → bind → serve →
//! graceful shutdown.
//!
//! - `deformd [--config FILE]`; environment `DEFORMD_*` overrides (see
//!   `config/default.toml`).
//! - Prints `listening on http://ADDR` on stdout once bound, before the first
//!   request is accepted; logs go to stderr (text, or JSON with
//!   `log_format = "json"`).
//! - Templates and sessions load after binding: `/ready` answers 503 until
//!   they are loaded, and again once draining.
//! - SIGTERM/SIGINT: readiness turns 503, the listener closes, in-flight
//!   requests drain (bounded by the request timeout + 5 s), the store is
//!   closed, exit 0. Cannot start: one line on stderr and an exit code
//!   (docs/operations.md "Exit codes"): 2 for a bad command line or config,
//!   3 for a store that cannot be opened or read (the line names the file
//!   and what to do), 1 for anything else (port taken, ...).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use deformd::api::AppState;
use deformd::config::{Config, LogFormat};
use deformd::session::{Error, Service, StoreError};
use tracing_subscriber::EnvFilter;

const USAGE: &str = "usage: deformd [--config FILE]\n\
Serves the deformd HTTP API. Keys: config/default.toml; environment DEFORMD_* overrides.";

fn main() -> ExitCode {
    deformd::memory::return_freed_memory();
    let mut config_file: Option<PathBuf> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--config" | "-c" => match args.next() {
                Some(f) => config_file = Some(PathBuf::from(f)),
                None => return fail(2, "--config needs a file name"),
            },
            "--help" | "-h" => {
                println!("{USAGE}");
                return ExitCode::SUCCESS;
            }
            "--version" | "-V" => {
                println!("deformd {}", env!("CARGO_PKG_VERSION"));
                return ExitCode::SUCCESS;
            }
            other => return fail(2, &format!("unknown argument {other:?} ({USAGE})")),
        }
    }
    let cfg = match Config::load(config_file.as_deref()) {
        Ok(c) => c,
        Err(e) => return fail(2, &e.to_string()),
    };
    if let Err(e) = init_tracing(&cfg) {
        return fail(2, &e);
    }
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => return fail(1, &format!("cannot start the runtime: {e}")),
    };
    match rt.block_on(run(cfg)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Store(what, e)) => fail(
            EXIT_STORE,
            &format!(
                "cannot {what} the store {}: {}; {}",
                e.path,
                e.reason,
                e.remedy()
            ),
        ),
        Err(Failure::Other(e)) => fail(1, &e),
    }
}

/// Exit code of a store that cannot be opened or read.
const EXIT_STORE: u8 = 3;

/// Why `run` ended in failure.
enum Failure {
    /// The store could not be opened or read ("open", "load").
    Store(&'static str, StoreError),
    Other(String),
}

impl From<String> for Failure {
    fn from(s: String) -> Failure {
        Failure::Other(s)
    }
}

/// A service error while opening or loading: store faults get their own exit code.
fn store_failure(what: &'static str, e: Error) -> Failure {
    match e {
        Error::Storage(s) => Failure::Store(what, s),
        other => Failure::Other(format!("cannot {what} the store: {other}")),
    }
}

fn fail(code: u8, reason: &str) -> ExitCode {
    let line = reason.split_whitespace().collect::<Vec<_>>().join(" ");
    eprintln!("deformd: {line}");
    ExitCode::from(code)
}

fn init_tracing(cfg: &Config) -> Result<(), String> {
    let filter = EnvFilter::try_new(&cfg.log)
        .map_err(|e| format!("invalid log filter {:?}: {e}", cfg.log))?;
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    let r = match cfg.log_format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder
            .json()
            .flatten_event(true)
            .with_current_span(true)
            .with_span_list(false)
            .try_init(),
    };
    r.map_err(|e| format!("cannot set up logging: {e}"))
}

async fn run(cfg: Config) -> Result<(), Failure> {
    let cfg = Arc::new(cfg);
    let service = Service::open(cfg.clone()).map_err(|e| store_failure("open", e))?;
    let listener = tokio::net::TcpListener::bind(&cfg.bind)
        .await
        .map_err(|e| format!("cannot listen on {}: {e}", cfg.bind))?;
    let addr = listener
        .local_addr()
        .map_err(|e| format!("cannot read the bound address: {e}"))?;
    {
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "listening on http://{addr}");
        let _ = out.flush();
    }
    tracing::info!(%addr, data_dir = %cfg.data_dir.display(), "listening");
    if cfg.auth_tokens.is_empty() && !addr.ip().is_loopback() {
        tracing::warn!(%addr, "no auth_tokens: every client reachable on this address sees, changes and deletes everything; set DEFORMD_AUTH_TOKENS");
    }

    let (fatal_tx, fatal_rx) = tokio::sync::oneshot::channel::<Failure>();
    {
        let s = service.clone();
        tokio::spawn(async move {
            match s.load().await {
                Ok(r) => tracing::info!(
                    builtins = r.builtins,
                    templates = r.templates,
                    sessions = r.sessions,
                    skipped = r.skipped,
                    "ready"
                ),
                Err(e) => {
                    let _ = fatal_tx.send(store_failure("load", e));
                }
            }
        });
    }
    let sweeper = service.spawn_sweeper();
    let app = deformd::app(AppState::new(service.clone()));

    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let fatal = Arc::new(tokio::sync::Mutex::new(None::<Failure>));
    let signal = {
        let s = service.clone();
        let fatal = fatal.clone();
        async move {
            tokio::select! {
                _ = shutdown_signal() => tracing::info!("shutdown signal received, draining"),
                // A dropped sender (load succeeded) disables this branch.
                Ok(msg) = fatal_rx => *fatal.lock().await = Some(msg),
            }
            s.start_draining();
            let _ = stop_tx.send(true);
        }
    };
    let serve = axum::serve(listener, app).with_graceful_shutdown(signal);
    let drain_limit = cfg.limits.request_timeout + Duration::from_secs(5);
    let mut stop = stop_rx;
    let drained = async move {
        let _ = stop.wait_for(|s| *s).await;
        tokio::time::sleep(drain_limit).await;
    };
    tokio::select! {
        r = serve => r.map_err(|e| format!("server error: {e}"))?,
        _ = drained => tracing::warn!("drain limit reached; closing with requests in flight"),
    }
    sweeper.abort();
    if let Err(e) = service.close() {
        tracing::error!(error = %e, "closing the store failed");
    }
    if let Some(msg) = fatal.lock().await.take() {
        return Err(msg);
    }
    tracing::info!("bye");
    Ok(())
}

async fn shutdown_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}
