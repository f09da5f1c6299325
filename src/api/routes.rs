//! Request handlers: thin adapters from HTTP (extractors, negotiation,
//! headers) to [`Service`] calls and back. No CPU-heavy work here.

use std::sync::Arc;
use std::time::Duration;

use axum::extract::State;
use axum::http::{header, HeaderMap, HeaderName, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Serialize;

use super::error::{from_service, ApiError};
use super::etag::{etag, if_match, not_modified};
use super::extract::{Deadline, Id, JsonBody, QueryMap, RawBody};
use super::negotiate::negotiate;
use super::parse;
use super::AppState;
use crate::session::sketch::SketchKind;
use crate::session::{
    Answer, Error, Service, SketchFigures, Snapshot, TargetKind, Template, Tenant,
};

/// Revision header on session answers (same number as the ETag).
pub const REVISION_HEADER: HeaderName = HeaderName::from_static("deformd-revision");

type ApiResult = Result<Response, ApiError>;

impl AppState {
    fn err(&self, e: Error) -> ApiError {
        from_service(e, self.service.config().cpu.retry_after_s)
    }

    fn svc(&self) -> &Arc<Service> {
        &self.service
    }
}

// ---- bodies ----

#[derive(Serialize)]
struct Bbox {
    min: [f64; 3],
    max: [f64; 3],
}

/// docs/http.md `TemplateSummary`.
#[derive(Serialize)]
pub struct TemplateSummary {
    id: String,
    name: String,
    builtin: bool,
    vertices: usize,
    faces: usize,
    components: usize,
    boundary_loops: usize,
    bbox: Bbox,
}

impl From<&Template> for TemplateSummary {
    fn from(t: &Template) -> Self {
        TemplateSummary {
            id: t.id.clone(),
            name: t.name.clone(),
            builtin: t.builtin,
            vertices: t.mesh.positions.len(),
            faces: t.mesh.triangles.len(),
            components: t.components,
            boundary_loops: t.boundary_loops,
            bbox: Bbox {
                min: t.bbox.0,
                max: t.bbox.1,
            },
        }
    }
}

#[derive(Serialize)]
struct HandleSummary<'a> {
    name: Option<&'a str>,
    vertices: usize,
    target: TargetKind,
}

/// docs/http.md `SessionSummary`.
#[derive(Serialize)]
struct SessionSummary<'a> {
    id: &'a str,
    template: &'a str,
    method: &'a str,
    weights: &'a str,
    free_parts: &'a str,
    vertices: usize,
    faces: usize,
    revision: u64,
    handles: Vec<HandleSummary<'a>>,
    anchors: usize,
    created_at: &'a str,
    updated_at: &'a str,
    /// The session's accumulated similarity (column-major 4×4).
    alignment: [f64; 16],
    /// Strokes and correspondences of the stored sketch constraints.
    strokes: usize,
    correspondences: usize,
}

/// The 4×4 identity, column-major.
const IDENTITY: [f64; 16] = [
    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
];

fn session_summary(t: &Template, s: &Snapshot) -> Response {
    let r = &s.record;
    let body = SessionSummary {
        id: &r.id,
        template: &r.template,
        method: r.method.name(),
        weights: r.weights.name(),
        free_parts: r.free_parts.name(),
        vertices: t.mesh.positions.len(),
        faces: t.mesh.triangles.len(),
        revision: r.revision,
        handles: r
            .handles
            .iter()
            .map(|h| HandleSummary {
                name: h.name.as_deref(),
                vertices: h.vertices.len(),
                target: h.target,
            })
            .collect(),
        anchors: r.anchors.len(),
        created_at: &r.created_at,
        updated_at: &r.updated_at,
        alignment: r.alignment.unwrap_or(IDENTITY),
        strokes: r.sketch.as_ref().map_or(0, |s| s.strokes),
        correspondences: r.sketch.as_ref().map_or(0, |s| s.correspondences),
    };
    let mut res = Json(body).into_response();
    revision_headers(res.headers_mut(), r.revision);
    res
}

fn revision_headers(h: &mut HeaderMap, revision: u64) {
    h.insert(header::ETAG, etag(revision));
    h.insert(REVISION_HEADER, HeaderValue::from(revision));
}

/// `Server-Timing: factorize;dur=1.234, solve;dur=..., encode;dur=...`
pub fn server_timing(t: &[(&str, f64)]) -> String {
    t.iter()
        .map(|(k, v)| format!("{k};dur={:.3}", if v.is_finite() { *v } else { 0.0 }))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The figures of a sketch answer as `Deformd-Alignment*` / `Deformd-Fit-*` headers.
fn sketch_headers(h: &mut HeaderMap, s: &SketchFigures) {
    let mut put = |name: &'static str, value: String| {
        if let Ok(v) = HeaderValue::from_str(&value) {
            h.insert(HeaderName::from_static(name), v);
        }
    };
    if let Some(a) = &s.alignment {
        let m: Vec<String> = a.matrix.iter().map(|x| x.to_string()).collect();
        put("deformd-alignment", m.join(","));
        put("deformd-alignment-scale", a.scale.to_string());
        put("deformd-alignment-rms", a.rms.to_string());
        put("deformd-alignment-coplanar", a.coplanar.to_string());
    }
    if let Some(f) = &s.fit {
        put("deformd-fit-rms", f.rms.to_string());
        put("deformd-fit-matched", f.matched.to_string());
        put("deformd-fit-rounds", f.rounds.to_string());
    }
}

fn mesh_response(a: Answer, with_revision: bool) -> Response {
    let mut res = (StatusCode::OK, a.body).into_response();
    let h = res.headers_mut();
    if let Some(s) = &a.sketch {
        sketch_headers(h, s);
    }
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(a.content_type),
    );
    h.insert(header::VARY, HeaderValue::from_static("accept"));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    if with_revision {
        revision_headers(h, a.revision);
    } else {
        h.insert(header::ETAG, etag(a.revision));
    }
    if let Ok(v) = HeaderValue::from_str(&server_timing(&a.timings_ms)) {
        h.insert(HeaderName::from_static("server-timing"), v);
    }
    res
}

fn not_modified_response(revision: u64) -> Response {
    let mut res = StatusCode::NOT_MODIFIED.into_response();
    revision_headers(res.headers_mut(), revision);
    res
}

// ---- operations ----

pub async fn health() -> Response {
    Json(serde_json::json!({"status": "ok"})).into_response()
}

pub async fn ready(State(st): State<AppState>) -> ApiResult {
    if st.service.is_ready() {
        Ok(Json(serde_json::json!({"status": "ok"})).into_response())
    } else {
        let detail = if st.service.is_loaded() {
            "draining: shutting down"
        } else {
            "starting: loading templates and sessions"
        };
        Err(ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "unavailable", detail).retry_after(1))
    }
}

pub async fn metrics(State(st): State<AppState>) -> Response {
    st.service.publish_gauges();
    st.metrics.run_upkeep();
    (
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
        )],
        st.metrics.render(),
    )
        .into_response()
}

// ---- templates ----

pub async fn list_templates(State(st): State<AppState>, tenant: Tenant) -> ApiResult {
    if !st.service.is_loaded() {
        return Err(st.err(Error::Starting));
    }
    let list: Vec<TemplateSummary> = st
        .service
        .templates(&tenant)
        .iter()
        .map(|t| t.as_ref().into())
        .collect();
    Ok(Json(serde_json::json!({ "templates": list })).into_response())
}

pub async fn upload_template(
    State(st): State<AppState>,
    tenant: Tenant,
    Deadline(deadline): Deadline,
    QueryMap(q): QueryMap,
    body: RawBody,
) -> ApiResult {
    if body.bytes.is_empty() {
        return Err(ApiError::bad_request(
            "the body is empty; send the mesh file",
        ));
    }
    let t = st
        .svc()
        .upload_template(
            &tenant,
            q.get("name").cloned(),
            body.content_type,
            body.bytes,
            deadline,
        )
        .await
        .map_err(|e| st.err(e))?;
    let mut res = (StatusCode::CREATED, Json(TemplateSummary::from(t.as_ref()))).into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("/v1/templates/{}", t.id)) {
        res.headers_mut().insert(header::LOCATION, v);
    }
    Ok(res)
}

pub async fn get_template(
    State(st): State<AppState>,
    tenant: Tenant,
    Deadline(deadline): Deadline,
    Id(id): Id,
    QueryMap(q): QueryMap,
    h: HeaderMap,
) -> ApiResult {
    let enc = negotiate(&h, &q)?;
    let a = st
        .svc()
        .template_mesh(&id, &tenant, enc, deadline)
        .await
        .map_err(|e| st.err(e))?;
    Ok(mesh_response(a, false))
}

pub async fn delete_template(State(st): State<AppState>, tenant: Tenant, Id(id): Id) -> ApiResult {
    st.svc()
        .delete_template(&id, &tenant)
        .await
        .map_err(|e| st.err(e))?;
    Ok(StatusCode::NO_CONTENT.into_response())
}

// ---- sessions ----

pub async fn create_session(
    State(st): State<AppState>,
    tenant: Tenant,
    JsonBody(v): JsonBody,
) -> ApiResult {
    let spec = parse::session_create(&v, &st.service.config().limits)?;
    let (slot, snap) = st
        .svc()
        .create_session(spec, &tenant)
        .await
        .map_err(|e| st.err(e))?;
    let mut res = session_summary(&slot.template, &snap);
    *res.status_mut() = StatusCode::CREATED;
    if let Ok(v) = HeaderValue::from_str(&format!("/v1/sessions/{}", snap.record.id)) {
        res.headers_mut().insert(header::LOCATION, v);
    }
    Ok(res)
}

pub async fn get_session(State(st): State<AppState>, tenant: Tenant, Id(id): Id) -> ApiResult {
    let (slot, snap) = st.service.session(&id, &tenant).map_err(|e| st.err(e))?;
    Ok(session_summary(&slot.template, &snap))
}

pub async fn delete_session(State(st): State<AppState>, tenant: Tenant, Id(id): Id) -> ApiResult {
    st.svc()
        .delete_session(&id, &tenant)
        .await
        .map_err(|e| st.err(e))?;
    Ok(StatusCode::NO_CONTENT.into_response())
}

pub async fn get_mesh(
    State(st): State<AppState>,
    tenant: Tenant,
    Deadline(deadline): Deadline,
    Id(id): Id,
    QueryMap(q): QueryMap,
    h: HeaderMap,
) -> ApiResult {
    let enc = negotiate(&h, &q)?;
    let (_, snap) = st.service.session(&id, &tenant).map_err(|e| st.err(e))?;
    if not_modified(&h, snap.record.revision) {
        return Ok(not_modified_response(snap.record.revision));
    }
    let a = st
        .svc()
        .session_mesh(&id, &tenant, enc, deadline)
        .await
        .map_err(|e| st.err(e))?;
    Ok(mesh_response(a, true))
}

pub async fn put_handles(
    State(st): State<AppState>,
    tenant: Tenant,
    Deadline(deadline): Deadline,
    Id(id): Id,
    QueryMap(q): QueryMap,
    h: HeaderMap,
    JsonBody(v): JsonBody,
) -> ApiResult {
    let enc = negotiate(&h, &q)?;
    let expected = if_match(&h)?;
    let spec = parse::handles_update(&v)?;
    let a = st
        .svc()
        .set_handles(&id, &tenant, spec, expected, enc, deadline)
        .await
        .map_err(|e| st.err(e))?;
    Ok(mesh_response(a, true))
}

/// `POST /align`: similarity alignment of the session to the sketch.
pub async fn align(
    st: State<AppState>,
    tenant: Tenant,
    deadline: Deadline,
    id: Id,
    q: QueryMap,
    h: HeaderMap,
    body: JsonBody,
) -> ApiResult {
    sketch(st, tenant, deadline, id, q, h, body, SketchKind::Align).await
}

/// `POST /strokes`: alignment (unless `align: false`) and fit to the strokes.
pub async fn strokes(
    st: State<AppState>,
    tenant: Tenant,
    deadline: Deadline,
    id: Id,
    q: QueryMap,
    h: HeaderMap,
    body: JsonBody,
) -> ApiResult {
    sketch(st, tenant, deadline, id, q, h, body, SketchKind::Strokes).await
}

#[allow(clippy::too_many_arguments)] // the extractors of the two sketch routes
async fn sketch(
    State(st): State<AppState>,
    tenant: Tenant,
    Deadline(deadline): Deadline,
    Id(id): Id,
    QueryMap(q): QueryMap,
    h: HeaderMap,
    JsonBody(v): JsonBody,
    kind: SketchKind,
) -> ApiResult {
    // An unknown session is a 404 whatever the body says.
    st.service.session(&id, &tenant).map_err(|e| st.err(e))?;
    let enc = negotiate(&h, &q)?;
    let expected = if_match(&h)?;
    let spec = parse::sketch_update(&v)?;
    let a = st
        .svc()
        .sketch(&id, &tenant, kind, spec, expected, enc, deadline)
        .await
        .map_err(|e| st.err(e))?;
    Ok(mesh_response(a, true))
}

// ---- debug (config `debug.routes`) ----

pub async fn debug_panic() -> Response {
    panic!("panic requested through /debug/panic");
}

pub async fn debug_hold(
    State(st): State<AppState>,
    Deadline(deadline): Deadline,
    QueryMap(q): QueryMap,
) -> ApiResult {
    let ms: u64 = q
        .get("ms")
        .and_then(|m| m.parse().ok())
        .unwrap_or(1000)
        .min(60_000);
    let permit = st
        .service
        .cpu()
        .acquire(deadline)
        .await
        .map_err(|e| st.err(e.into()))?;
    tokio::time::sleep(Duration::from_millis(ms)).await;
    drop(permit);
    Ok(Json(serde_json::json!({ "held_ms": ms })).into_response())
}

pub async fn debug_cpu(State(st): State<AppState>) -> Response {
    Json(st.service.cpu_stats()).into_response()
}

pub async fn not_found() -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, "not-found", "no such route")
}
