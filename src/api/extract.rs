//! Extractors that answer problem+json instead of axum's plain-text
//! rejections: JSON bodies, raw upload bodies, path ids, query maps and the
//! request deadline.

use std::collections::HashMap;
use std::time::Instant;

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Path, Query, Request};
use axum::http::request::Parts;
use axum::http::{header, HeaderMap, StatusCode};
use serde_json::Value;

use super::error::ApiError;

/// A JSON body, parsed into a [`Value`] (typed parsing with JSON pointers is
/// done by `api::parse`). 415 without a JSON Content-Type, 413 over the body
/// limit, 400 when it is not JSON.
pub struct JsonBody(pub Value);

/// A raw upload body with its Content-Type.
pub struct RawBody {
    pub content_type: Option<String>,
    pub bytes: Bytes,
}

/// The `{id}` path segment.
pub struct Id(pub String);

/// The query string as a map (last value wins).
pub struct QueryMap(pub HashMap<String, String>);

async fn read_body(req: Request) -> Result<Bytes, ApiError> {
    Bytes::from_request(req, &()).await.map_err(|r| {
        if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::from_status(StatusCode::PAYLOAD_TOO_LARGE)
        } else {
            ApiError::bad_request(format!("cannot read the body: {}", r.body_text()))
        }
    })
}

fn content_type(h: &HeaderMap) -> Option<String> {
    h.get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .map(str::to_string)
}

fn is_json(ct: &str) -> bool {
    let essence = ct
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    essence == crate::media::JSON
        || (essence.starts_with("application/") && essence.ends_with("+json"))
}

impl<S: Send + Sync> FromRequest<S> for JsonBody {
    type Rejection = ApiError;

    async fn from_request(req: Request, _: &S) -> Result<Self, ApiError> {
        match content_type(req.headers()) {
            Some(ct) if is_json(&ct) => {}
            Some(ct) => {
                return Err(ApiError::new(
                    StatusCode::UNSUPPORTED_MEDIA_TYPE,
                    "unsupported-media-type",
                    format!("expected Content-Type application/json, got {ct:?}"),
                ))
            }
            None => {
                return Err(ApiError::new(
                    StatusCode::UNSUPPORTED_MEDIA_TYPE,
                    "unsupported-media-type",
                    "expected Content-Type application/json",
                ))
            }
        }
        let bytes = read_body(req).await?;
        serde_json::from_slice(&bytes).map(JsonBody).map_err(|e| {
            // JSON has no NaN/Infinity; a literal too large for f64 is the
            // only way to send a non-finite number: a 422, not a syntax error.
            if e.to_string().starts_with("number out of range") {
                ApiError::new(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "non-finite",
                    format!("a number is not finite as an f64: {e}"),
                )
            } else {
                ApiError::bad_request(format!("the body is not valid JSON: {e}"))
            }
        })
    }
}

impl<S: Send + Sync> FromRequest<S> for RawBody {
    type Rejection = ApiError;

    async fn from_request(req: Request, _: &S) -> Result<Self, ApiError> {
        let content_type = content_type(req.headers());
        let bytes = read_body(req).await?;
        Ok(RawBody {
            content_type,
            bytes,
        })
    }
}

impl<S: Send + Sync> FromRequestParts<S> for Id {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, s: &S) -> Result<Self, ApiError> {
        Path::<String>::from_request_parts(parts, s)
            .await
            .map(|Path(id)| Id(id))
            .map_err(|r| ApiError::bad_request(format!("bad path: {}", r.body_text())))
    }
}

impl<S: Send + Sync> FromRequestParts<S> for QueryMap {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, s: &S) -> Result<Self, ApiError> {
        Query::<HashMap<String, String>>::from_request_parts(parts, s)
            .await
            .map(|Query(q)| QueryMap(q))
            .map_err(|r| {
                ApiError::bad_request(format!("bad query string: {}", r.body_text())).field("query")
            })
    }
}

/// When a request's work must be done. The timeout middleware sets it on
/// arrival, before the body is read, so the service's own deadline and the
/// outer timeout (this plus a grace) count from the same instant: the outer
/// one cannot answer "timeout, nothing changed" while the service, still
/// within its deadline, goes on to commit.
#[derive(Debug, Clone, Copy)]
pub struct Deadline(pub Instant);

impl<S: Send + Sync> FromRequestParts<S> for Deadline {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, ApiError> {
        parts
            .extensions
            .get::<Deadline>()
            .copied()
            .ok_or_else(|| ApiError::internal("the request has no deadline"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_media_types() {
        assert!(is_json("application/json"));
        assert!(is_json("application/json; charset=utf-8"));
        assert!(is_json("application/merge-patch+json"));
        assert!(!is_json("text/plain"));
    }
}
