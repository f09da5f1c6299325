//! Problem details (RFC 9457): the one error shape of the service.
//!
//! Every failure is `application/problem+json` with a stable `type` URI
//! (`https://deformd.dev/problems/<kind>`), `title`, `status`, `detail`, and a
//! `field` (JSON pointer into the request) or `index` where one is at fault.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::media;
use crate::mesh::io::ImportError;
use crate::session::{CorrespondencePart, Error, HandlePart, Location, SelectorPart};

/// Prefix of every problem `type`.
pub const PROBLEM_BASE: &str = "https://deformd.dev/problems/";

/// An error answer.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    pub status: StatusCode,
    /// Stable slug, the last segment of the `type` URI.
    pub kind: &'static str,
    pub detail: String,
    pub field: Option<String>,
    pub index: Option<u64>,
    /// Seconds for `Retry-After` (429/503).
    pub retry_after: Option<u64>,
    /// Answer with `WWW-Authenticate: Bearer` (401).
    pub challenge: bool,
}

#[derive(Serialize)]
struct Problem<'a> {
    #[serde(rename = "type")]
    kind: String,
    title: &'a str,
    status: u16,
    detail: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    field: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    index: Option<u64>,
}

impl ApiError {
    pub fn new(status: StatusCode, kind: &'static str, detail: impl Into<String>) -> ApiError {
        ApiError {
            status,
            kind,
            detail: detail.into(),
            field: None,
            index: None,
            retry_after: None,
            challenge: false,
        }
    }

    pub fn field(mut self, pointer: impl Into<String>) -> ApiError {
        self.field = Some(pointer.into());
        self
    }

    pub fn index(mut self, i: u64) -> ApiError {
        self.index = Some(i);
        self
    }

    pub fn retry_after(mut self, s: u64) -> ApiError {
        self.retry_after = Some(s);
        self
    }

    /// 400 with a JSON pointer.
    pub fn bad_request(detail: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::BAD_REQUEST, "malformed-request", detail)
    }

    /// 422 with a JSON pointer.
    pub fn invalid(
        kind: &'static str,
        detail: impl Into<String>,
        pointer: impl Into<String>,
    ) -> ApiError {
        ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, kind, detail).field(pointer)
    }

    pub fn internal(detail: impl Into<String>) -> ApiError {
        ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", detail)
    }

    /// The generic problem for a bare status (fallbacks, layer answers).
    pub fn from_status(status: StatusCode) -> ApiError {
        let (kind, detail) = match status {
            StatusCode::NOT_FOUND => ("not-found", "no such resource"),
            StatusCode::METHOD_NOT_ALLOWED => (
                "method-not-allowed",
                "this resource does not accept that method",
            ),
            StatusCode::PAYLOAD_TOO_LARGE => {
                ("body-too-large", "the request body is over the size limit")
            }
            StatusCode::REQUEST_TIMEOUT | StatusCode::GATEWAY_TIMEOUT => {
                ("timeout", "the request ran out of time and changed nothing")
            }
            StatusCode::UNSUPPORTED_MEDIA_TYPE => {
                ("unsupported-media-type", "unsupported Content-Type")
            }
            StatusCode::INTERNAL_SERVER_ERROR => ("internal", "internal error"),
            StatusCode::SERVICE_UNAVAILABLE => {
                ("unavailable", "the service is unavailable; retry later")
            }
            s if s.is_client_error() => ("bad-request", "the request was refused"),
            _ => ("internal", "internal error"),
        };
        ApiError::new(status, kind, detail)
    }

    fn title(&self) -> &'static str {
        match self.kind {
            "index-out-of-range" => "Vertex index out of range",
            "empty-selection" => "Empty selection",
            "positions-count" => "Wrong number of positions",
            "non-finite" => "Non-finite number",
            "out-of-range" => "Coordinate outside the storable range",
            "factorization-too-large" => "Factorization over the memory budget",
            "stale-revision" => "Stale revision",
            "template-in-use" => "Template in use",
            "handle-on-anchor" => "Handle on an anchored vertex",
            "handle-outside-roi" => "Handle outside the region of interest",
            "builtin-template" => "Built-in template",
            "mesh-too-large" => "Mesh over the limits",
            "body-too-large" => "Body over the size limit",
            "too-many-sessions" => "Too many sessions",
            "factor-budget" => "Factorization memory budget used up",
            "busy" => "Server busy",
            "superseded" => "Superseded by a newer move",
            "timeout" => "Request timed out",
            "starting" => "Service starting",
            "not-acceptable" => "Not acceptable",
            "unauthorized" => "Unauthorized",
            _ => self.status.canonical_reason().unwrap_or("Error"),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = Problem {
            kind: format!("{PROBLEM_BASE}{}", self.kind),
            title: self.title(),
            status: self.status.as_u16(),
            detail: &self.detail,
            field: self.field.as_deref(),
            index: self.index,
        };
        let bytes = serde_json::to_vec(&body).unwrap_or_else(|_| b"{}".to_vec());
        let mut res = (self.status, bytes).into_response();
        let h = res.headers_mut();
        h.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static(media::PROBLEM_JSON),
        );
        if let Some(s) = self.retry_after {
            h.insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        if self.challenge {
            h.insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"deformd\""),
            );
        }
        res
    }
}

/// Map a service error; `retry` is the configured Retry-After in seconds.
pub fn from_service(e: Error, retry: u64) -> ApiError {
    use StatusCode as S;
    let detail = e.to_string();
    match e {
        Error::TemplateNotFound { at, .. } => {
            let mut a = ApiError::new(S::NOT_FOUND, "template-not-found", detail);
            a.field = at.map(pointer);
            a
        }
        Error::SessionNotFound { .. } => ApiError::new(S::NOT_FOUND, "session-not-found", detail),
        Error::BuiltinTemplate { .. } => ApiError::new(S::FORBIDDEN, "builtin-template", detail),
        Error::Conflict {
            kind, at, index, ..
        } => {
            let mut a = ApiError::new(S::CONFLICT, kind, detail);
            a.field = at.map(pointer);
            a.index = index;
            a
        }
        Error::StaleRevision { .. } => {
            ApiError::new(S::PRECONDITION_FAILED, "stale-revision", detail).field("If-Match")
        }
        Error::Invalid { kind, at, .. } => {
            let mut a = ApiError::new(S::UNPROCESSABLE_ENTITY, kind, detail);
            a.field = at.map(pointer);
            a
        }
        Error::IndexOutOfRange { index, at, .. } => {
            ApiError::invalid("index-out-of-range", detail, pointer(at)).index(index)
        }
        Error::Import(i) => from_import(i),
        Error::TooManySessions { .. } => {
            ApiError::new(S::TOO_MANY_REQUESTS, "too-many-sessions", detail).retry_after(retry)
        }
        Error::FactorBudget => {
            ApiError::new(S::SERVICE_UNAVAILABLE, "factor-budget", detail).retry_after(retry)
        }
        Error::TooLargeForMethod { .. } => {
            ApiError::new(S::PAYLOAD_TOO_LARGE, "mesh-too-large", detail)
                .field(pointer(Location::Method))
        }
        Error::FactorTooLarge { at, .. } => {
            ApiError::new(S::PAYLOAD_TOO_LARGE, "factorization-too-large", detail)
                .field(pointer(at))
        }
        Error::Busy => ApiError::new(S::SERVICE_UNAVAILABLE, "busy", detail).retry_after(retry),
        Error::Superseded => ApiError::new(S::CONFLICT, "superseded", detail),
        Error::Timeout => {
            ApiError::new(S::SERVICE_UNAVAILABLE, "timeout", detail).retry_after(retry)
        }
        Error::Starting => {
            ApiError::new(S::SERVICE_UNAVAILABLE, "starting", detail).retry_after(retry)
        }
        Error::Storage(_) => ApiError::new(S::INTERNAL_SERVER_ERROR, "storage", detail),
        Error::Internal(_) => ApiError::internal(detail),
    }
}

/// The JSON pointer of a request part, in the bodies of docs/http.md.
pub fn pointer(at: Location) -> String {
    fn selector(base: &str, part: SelectorPart) -> String {
        match part {
            SelectorPart::Vertices => format!("{base}/vertices"),
            SelectorPart::Vertex(j) => format!("{base}/vertices/{j}"),
            SelectorPart::Sphere => format!("{base}/sphere"),
            SelectorPart::Box => format!("{base}/box"),
        }
    }
    match at {
        Location::Template => "/template".into(),
        Location::Method => "/method".into(),
        Location::Anchors(p) => selector("/anchors", p),
        Location::Roi(p) => selector("/roi", p),
        Location::Handles => "/handles".into(),
        Location::Handle { handle, part } => {
            let base = format!("/handles/{handle}");
            match part {
                HandlePart::Whole => base,
                // A handle's selector keys sit in the handle object itself.
                HandlePart::Selector(p) => selector(&base, p),
                HandlePart::Target(kind) => format!("{base}/{}", kind.name()),
            }
        }
        Location::View => "/view".into(),
        Location::Strokes => "/strokes".into(),
        Location::Stroke { stroke, point } => match point {
            Some(j) => format!("/strokes/{stroke}/points/{j}"),
            None => format!("/strokes/{stroke}/points"),
        },
        Location::Correspondences => "/correspondences".into(),
        Location::Correspondence { index, part } => {
            let base = format!("/correspondences/{index}");
            match part {
                CorrespondencePart::Whole => base,
                CorrespondencePart::Stroke => format!("{base}/stroke"),
                CorrespondencePart::Point => format!("{base}/point"),
                CorrespondencePart::Vertex => format!("{base}/vertex"),
            }
        }
    }
}

fn from_import(e: ImportError) -> ApiError {
    use StatusCode as S;
    let detail = e.to_string();
    match e {
        ImportError::UnknownFormat => {
            ApiError::new(S::UNSUPPORTED_MEDIA_TYPE, "unsupported-media-type", detail)
        }
        ImportError::ContentTypeMismatch { .. } | ImportError::UnsupportedMediaType(_) => {
            ApiError::new(S::UNSUPPORTED_MEDIA_TYPE, "unsupported-media-type", detail)
                .field("Content-Type")
        }
        ImportError::TooManyVertices { .. } => {
            ApiError::new(S::PAYLOAD_TOO_LARGE, "mesh-too-large", detail)
        }
        ImportError::Syntax { .. } | ImportError::Gltf(_) => {
            ApiError::new(S::BAD_REQUEST, "malformed-mesh", detail)
        }
        ImportError::Unsupported(_) => {
            ApiError::new(S::UNPROCESSABLE_ENTITY, "unsupported-mesh", detail)
        }
        ImportError::GeometryExtension { pointer, .. }
        | ImportError::UnsupportedAt { pointer, .. } => {
            ApiError::invalid("unsupported-mesh", detail, pointer)
        }
        ImportError::Invalid { pointer, .. } => ApiError::invalid("invalid-mesh", detail, pointer),
        ImportError::Mesh(_) | ImportError::NoTriangles => {
            ApiError::new(S::UNPROCESSABLE_ENTITY, "invalid-mesh", detail)
        }
    }
}
