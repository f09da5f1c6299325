//! The HTTP API (docs/http.md, v1): the axum router, its middleware, request
//! parsing and problem+json errors.
//!
//! - [`app`] builds the router for the binary and the tests;
//! - [`routes`]: thin handlers calling [`crate::session::Service`];
//! - [`parse`]: JSON bodies → typed commands, with JSON pointers in errors;
//! - [`extract`]: extractors that never leak axum's plain-text rejections;
//! - [`negotiate`]: `Accept` / `?format=` → GLB, glTF or JSON;
//! - [`etag`]: entity tags and the `If-Match` / `If-None-Match` lists;
//! - [`auth`]: the bearer-token check and the request's tenant;
//! - [`error`]: [`ApiError`], the RFC 9457 problem shape, and the JSON
//!   pointers of the service's typed error locations.
//!
//! Middleware, outermost first: gzip compression when the client asks for it
//! and `compression` is on, a tracing span per request (method, path,
//! session, status, latency, Server-Timing), Prometheus request metrics by
//! route and status, a guard turning any non-problem error answer (405, a
//! layer's bare status) into problem+json, panic catching (500), the request
//! timeout (503 problem), and the body limit (`DefaultBodyLimit`, 413 problem).
//! `/v1` routes also check the bearer token when `auth_tokens` is set
//! ([`auth`]: the token's tenant goes to every service call, which finds
//! only that tenant's templates and sessions), and so does `/metrics` with
//! `metrics_auth`.
//!
//! Headers: mesh answers carry `ETag: "<revision>"`, `Deformd-Revision`,
//! `Server-Timing` (`wait`, `factorize` only when it ran, `solve`, `encode`,
//! `persist`) and `Vary: Accept`; `GET /mesh` honours `If-None-Match` (304).

pub mod auth;
pub mod error;
pub mod etag;
pub mod extract;
pub mod negotiate;
pub mod parse;
pub mod routes;

use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::extract::{DefaultBodyLimit, MatchedPath, Request};
use axum::http::{header, StatusCode};
use axum::middleware::{from_fn, from_fn_with_state, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use axum::Router;
use metrics_exporter_prometheus::{PrometheusBuilder, PrometheusHandle};
use tower::ServiceBuilder;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::compression::predicate::{DefaultPredicate, Predicate};
use tower_http::compression::{CompressionLayer, CompressionLevel};
use tower_http::trace::TraceLayer;
use tracing::Span;

pub use error::ApiError;

use crate::auth::Keyring;
use crate::session::Service;

/// Grace added to `limits.request_timeout` for the outer timeout: the service
/// enforces the deadline itself (and then changes nothing); the outer one only
/// catches what has no deadline of its own.
const TIMEOUT_GRACE: Duration = Duration::from_millis(500);

/// What every handler sees.
#[derive(Clone)]
pub struct AppState {
    pub service: Arc<Service>,
    pub metrics: PrometheusHandle,
    /// The configured `auth_tokens`, as digests.
    pub keys: Arc<Keyring>,
}

impl AppState {
    pub fn new(service: Arc<Service>) -> AppState {
        // Config::load refused malformed entries already; one that bypassed
        // it matches no token, and authentication stays on.
        let keys = Arc::new(Keyring::lenient(&service.config().auth_tokens));
        AppState {
            service,
            metrics: metrics_handle(),
            keys,
        }
    }
}

/// The process-wide Prometheus recorder (installed once; later calls share it).
pub fn metrics_handle() -> PrometheusHandle {
    static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();
    HANDLE
        .get_or_init(|| {
            let b = PrometheusBuilder::new();
            let b = b
                .set_buckets(&[
                    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0,
                    10.0,
                ])
                .unwrap_or_else(|_| PrometheusBuilder::new());
            let recorder = b.build_recorder();
            let handle = recorder.handle();
            // Another recorder already installed (an embedding program): keep
            // ours uninstalled; /metrics then shows nothing rather than failing.
            let _ = metrics::set_global_recorder(recorder);
            handle
        })
        .clone()
}

/// The router with every endpoint and middleware, on `state`.
pub fn app(state: AppState) -> Router {
    let cfg = state.service.config().clone();
    let v1 = Router::new()
        .route(
            "/v1/templates",
            get(routes::list_templates).post(routes::upload_template),
        )
        .route(
            "/v1/templates/{id}",
            get(routes::get_template).delete(routes::delete_template),
        )
        .route("/v1/sessions", post(routes::create_session))
        .route(
            "/v1/sessions/{id}",
            get(routes::get_session).delete(routes::delete_session),
        )
        .route("/v1/sessions/{id}/mesh", get(routes::get_mesh))
        .route("/v1/sessions/{id}/handles", put(routes::put_handles))
        .route("/v1/sessions/{id}/align", post(routes::align))
        .route("/v1/sessions/{id}/strokes", post(routes::strokes))
        .route_layer(from_fn_with_state(state.clone(), auth::auth));
    let mut metrics = Router::new().route("/metrics", get(routes::metrics));
    if cfg.metrics_auth {
        metrics = metrics.route_layer(from_fn_with_state(state.clone(), auth::auth));
    }
    let mut r = Router::new()
        .route("/health", get(routes::health))
        .route("/ready", get(routes::ready))
        .merge(metrics)
        .merge(v1);
    if cfg.debug.routes {
        r = r
            .route("/debug/panic", post(routes::debug_panic))
            .route("/debug/hold", post(routes::debug_hold))
            .route("/debug/cpu", get(routes::debug_cpu));
    }
    let timeout = cfg.limits.request_timeout;
    r.fallback(routes::not_found)
        .with_state(state)
        .layer(DefaultBodyLimit::max(cfg.limits.max_body_bytes))
        .layer(
            ServiceBuilder::new()
                .layer(
                    TraceLayer::new_for_http()
                        .make_span_with(make_span)
                        .on_request(())
                        .on_response(on_response)
                        .on_failure(()),
                )
                .layer(from_fn(track))
                .layer(from_fn(problem_guard))
                .layer(CatchPanicLayer::custom(on_panic))
                .layer(from_fn(move |req: Request, next: Next| {
                    with_timeout(timeout, req, next)
                })),
        )
        .layer(compression(cfg.compression))
}

/// gzip (fastest level) for clients that ask, when `enabled`; outermost, so
/// the other layers see the uncompressed answer.
fn compression(enabled: bool) -> CompressionLayer<impl Predicate> {
    let when = DefaultPredicate::new().and(
        move |_: StatusCode,
              _: axum::http::Version,
              _: &axum::http::HeaderMap,
              _: &axum::http::Extensions| { enabled },
    );
    CompressionLayer::new()
        .quality(CompressionLevel::Fastest)
        .compress_when(when)
}

fn make_span(req: &Request<Body>) -> Span {
    let path = req.uri().path();
    let session = path
        .strip_prefix("/v1/sessions/")
        .and_then(|r| r.split('/').next())
        .unwrap_or("");
    tracing::info_span!(
        "request",
        method = %req.method(),
        path = %path,
        session = %session,
        status = tracing::field::Empty,
        latency_ms = tracing::field::Empty,
        timings = tracing::field::Empty,
    )
}

fn on_response(res: &Response, latency: Duration, span: &Span) {
    span.record("status", res.status().as_u16());
    span.record("latency_ms", latency.as_secs_f64() * 1e3);
    if let Some(t) = res
        .headers()
        .get("server-timing")
        .and_then(|v| v.to_str().ok())
    {
        span.record("timings", t);
    }
    // A 503 is load shed by design (counted in the metrics), not a fault:
    // logging each at warn would flood the log exactly under overload.
    if res.status().is_server_error() && res.status() != StatusCode::SERVICE_UNAVAILABLE {
        tracing::warn!("answered");
    } else {
        tracing::info!("answered");
    }
}

/// Request count and latency by route template, method and status.
async fn track(req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|m| m.as_str().to_string())
        .unwrap_or_else(|| "unmatched".to_string());
    let method = req.method().to_string();
    let t0 = Instant::now();
    let res = next.run(req).await;
    let status = res.status().as_u16().to_string();
    metrics::counter!("deformd_http_requests_total", "route" => route.clone(), "method" => method.clone(), "status" => status)
        .increment(1);
    metrics::histogram!("deformd_http_request_duration_seconds", "route" => route, "method" => method)
        .record(t0.elapsed().as_secs_f64());
    res
}

/// Any error answer that is not problem+json yet (axum's 405, a layer's bare
/// status) becomes one; its other headers (Allow, Retry-After) are kept.
async fn problem_guard(req: Request, next: Next) -> Response {
    let res = next.run(req).await;
    let status = res.status();
    let is_problem = res.headers().get(header::CONTENT_TYPE).is_some_and(|v| {
        v.as_bytes()
            .starts_with(crate::media::PROBLEM_JSON.as_bytes())
    });
    if status.as_u16() < 400 || is_problem {
        return res;
    }
    let (mut parts, _) = res.into_parts();
    let problem = ApiError::from_status(status).into_response();
    let (pparts, body) = problem.into_parts();
    parts.headers.remove(header::CONTENT_LENGTH);
    if let Some(ct) = pparts.headers.get(header::CONTENT_TYPE) {
        parts.headers.insert(header::CONTENT_TYPE, ct.clone());
    }
    Response::from_parts(parts, body)
}

fn on_panic(p: Box<dyn std::any::Any + Send + 'static>) -> Response {
    let msg = p
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "panic".to_string());
    tracing::error!(panic = %msg, "a handler panicked");
    ApiError::internal("the request failed unexpectedly; the service is still running")
        .into_response()
}

/// Give the request its [`Deadline`](extract::Deadline) (`limit` from now)
/// and answer 503 if it is still running `TIMEOUT_GRACE` after it.
async fn with_timeout(limit: Duration, mut req: Request, next: Next) -> Response {
    req.extensions_mut()
        .insert(extract::Deadline(Instant::now() + limit));
    let limit = limit + TIMEOUT_GRACE;
    match tokio::time::timeout(limit, next.run(req)).await {
        Ok(r) => r,
        Err(_) => ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "timeout",
            format!("the request took longer than {} ms", limit.as_millis()),
        )
        .retry_after(1)
        .into_response(),
    }
}
