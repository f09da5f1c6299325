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
        json_value(&bytes).map(JsonBody)
    }
}

/// The JSON value of a request body: 400 when it is not JSON, 422
/// `non-finite` (with the pointer of the literal when it can be located)
/// when a number is too large for an f64. The one parse of every JSON body.
pub fn json_value(bytes: &[u8]) -> Result<Value, ApiError> {
    serde_json::from_slice(bytes).map_err(|e| {
        // JSON has no NaN/Infinity; a literal too large for f64 is the
        // only way to send a non-finite number: a 422, not a syntax error.
        if is_out_of_range(&e) {
            let a = ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "non-finite",
                format!("a number is not finite as an f64: {e}"),
            );
            match out_of_range_pointer(bytes, &e) {
                Some(pointer) => a.field(pointer),
                None => a,
            }
        } else {
            ApiError::bad_request(format!("the body is not valid JSON: {e}"))
        }
    })
}

fn is_out_of_range(e: &serde_json::Error) -> bool {
    e.to_string().starts_with("number out of range")
}

/// Most out-of-range literals [`out_of_range_pointer`] steps over.
const MAX_OUT_OF_RANGE: usize = 64;

/// The JSON pointer (RFC 6901) of the number literal too large for an f64
/// that stopped the parse of `body` with `e`: the literal is replaced by a
/// marker string (later out-of-range literals by 0) and the body parsed
/// again, then the marker is looked for. `None` when it cannot be located.
fn out_of_range_pointer(body: &[u8], e: &serde_json::Error) -> Option<String> {
    // The marker as JSON text, and as the string it parses to.
    const MARKER_JSON: &[u8] = br#""\u0000deformd-non-finite""#;
    const MARKER: &str = "\0deformd-non-finite";
    let mut text = body.to_vec();
    let (mut line, mut column) = (e.line(), e.column());
    for k in 0..MAX_OUT_OF_RANGE {
        let (start, end) = number_at(&text, line, column)?;
        let with: &[u8] = if k == 0 { MARKER_JSON } else { b"0" };
        text.splice(start..end, with.iter().copied());
        match serde_json::from_slice::<Value>(&text) {
            Ok(v) => return find_string(&v, MARKER, &mut String::new()),
            Err(e) if is_out_of_range(&e) => (line, column) = (e.line(), e.column()),
            Err(_) => return None,
        }
    }
    None
}

/// The byte range of the number literal that ends at or just before
/// `column` (1-based) of `line` (1-based) of `text`.
fn number_at(text: &[u8], line: usize, column: usize) -> Option<(usize, usize)> {
    let line_start = if line <= 1 {
        0
    } else {
        text.iter()
            .enumerate()
            .filter(|(_, &b)| b == b'\n')
            .nth(line - 2)?
            .0
            + 1
    };
    let numeric = |b: u8| b.is_ascii_digit() || matches!(b, b'+' | b'-' | b'.' | b'e' | b'E');
    let mut end = (line_start + column).min(text.len());
    while end > line_start && !numeric(text[end - 1]) {
        end -= 1;
    }
    while end < text.len() && numeric(text[end]) {
        end += 1;
    }
    let mut start = end;
    while start > 0 && numeric(text[start - 1]) {
        start -= 1;
    }
    (start < end).then_some((start, end))
}

/// The pointer below `at` of the first string equal to `marker` in `v`.
fn find_string(v: &Value, marker: &str, at: &mut String) -> Option<String> {
    let child = |key: &str, c: &Value, at: &mut String| {
        let len = at.len();
        at.push('/');
        at.push_str(&key.replace('~', "~0").replace('/', "~1"));
        let found = find_string(c, marker, at);
        at.truncate(len);
        found
    };
    match v {
        Value::String(s) if s == marker => Some(at.clone()),
        Value::Array(a) => a
            .iter()
            .enumerate()
            .find_map(|(i, c)| child(&i.to_string(), c, at)),
        Value::Object(o) => o.iter().find_map(|(k, c)| child(k, c, at)),
        _ => None,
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

    /// The pointer of the first literal too large for an f64, wherever it is.
    #[test]
    fn out_of_range_numbers_are_located() {
        let at = |body: &str| {
            let e = serde_json::from_str::<Value>(body).unwrap_err();
            assert!(is_out_of_range(&e), "{body}: {e}");
            out_of_range_pointer(body.as_bytes(), &e)
        };
        assert_eq!(at(r#"{"a": [1, 1e999]}"#).as_deref(), Some("/a/1"));
        assert_eq!(at(r#"{"a":[1,-1E+999,2]}"#).as_deref(), Some("/a/1"));
        assert_eq!(at("[1e999]").as_deref(), Some("/0"));
        assert_eq!(at("1e999").as_deref(), Some(""));
        assert_eq!(
            at("{\"strokes\": [\n {\"points\": [[0, 0],\n  [2e400, 1]]}]}").as_deref(),
            Some("/strokes/0/points/1/0")
        );
        // The first of several, keys escaped (RFC 6901).
        assert_eq!(
            at(r#"{"x": 1, "a/b~c": {"k": [0, 1e999, 3e999]}, "z": -9e999}"#).as_deref(),
            Some("/a~1b~0c/k/1")
        );
        assert_eq!(at(r#"{"v": 12345e99999}"#).as_deref(), Some("/v"));
    }
}
