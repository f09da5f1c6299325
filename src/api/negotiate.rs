//! Content negotiation of mesh answers: `?format=glb|gltf|json` overrides
//! `Accept`; otherwise the best `Accept` range wins (q-values honoured, the
//! most specific matching range decides a type's q; ties go to GLB, then
//! glTF, then JSON). A missing or empty `Accept` means GLB. Nothing acceptable → 406.

use std::collections::HashMap;

use axum::http::{header, HeaderMap, StatusCode};

use super::error::ApiError;
use crate::session::Encoding;

/// What a mesh answer can be, in the order ties are broken.
const CANDIDATES: [Encoding; 3] = [Encoding::Glb, Encoding::Gltf, Encoding::Json];

/// Pick the representation of a mesh answer.
pub fn negotiate(
    headers: &HeaderMap,
    query: &HashMap<String, String>,
) -> Result<Encoding, ApiError> {
    if let Some(f) = query.get("format") {
        return match f.as_str() {
            "glb" => Ok(Encoding::Glb),
            "gltf" => Ok(Encoding::Gltf),
            "json" => Ok(Encoding::Json),
            other => Err(ApiError::bad_request(format!(
                "format must be glb, gltf or json, not {other:?}"
            ))
            .field("format")),
        };
    }
    let accept = match headers
        .get_all(header::ACCEPT)
        .iter()
        .map(|v| v.to_str())
        .collect::<Result<Vec<_>, _>>()
    {
        Ok(v) => v.join(","),
        Err(_) => return Err(not_acceptable("the Accept header is not ASCII")),
    };
    if accept.trim().is_empty() {
        return Ok(Encoding::Glb);
    }
    pick(&accept).ok_or_else(|| {
        not_acceptable(&format!(
            "cannot answer {accept:?}; available: {}",
            CANDIDATES.map(Encoding::media_type).join(", ")
        ))
    })
}

fn not_acceptable(detail: &str) -> ApiError {
    ApiError::new(StatusCode::NOT_ACCEPTABLE, "not-acceptable", detail)
}

/// One parsed media range: type, subtype, q.
fn ranges(accept: &str) -> Vec<(String, String, f64)> {
    accept
        .split(',')
        .filter_map(|r| {
            let mut parts = r.split(';');
            let mt = parts.next()?.trim().to_ascii_lowercase();
            let (t, s) = mt.split_once('/')?;
            let mut q = 1.0;
            for p in parts {
                if let Some((k, v)) = p.split_once('=') {
                    if k.trim().eq_ignore_ascii_case("q") {
                        q = v
                            .trim()
                            .parse::<f64>()
                            .ok()
                            .filter(|q| (0.0..=1.0).contains(q))
                            .unwrap_or(0.0);
                    }
                }
            }
            Some((t.trim().to_string(), s.trim().to_string(), q))
        })
        .collect()
}

fn pick(accept: &str) -> Option<Encoding> {
    let rs = ranges(accept);
    let mut best: Option<(Encoding, f64)> = None;
    for enc in CANDIDATES {
        let (t, s) = enc.media_type().split_once('/').unwrap_or_default();
        // The most specific matching range decides this type's q.
        let mut q: Option<(u8, f64)> = None;
        for (rt, rsub, rq) in &rs {
            let spec = if rt == t && rsub == s {
                3
            } else if rt == t && rsub == "*" {
                2
            } else if rt == "*" && rsub == "*" {
                1
            } else {
                continue;
            };
            if q.is_none_or(|(sp, _)| spec > sp) {
                q = Some((spec, *rq));
            }
        }
        if let Some((_, q)) = q {
            if q > 0.0 && best.is_none_or(|(_, b)| q > b) {
                best = Some((enc, q));
            }
        }
    }
    best.map(|(e, _)| e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn n(accept: Option<&str>, format: Option<&str>) -> Result<Encoding, ApiError> {
        let mut h = HeaderMap::new();
        if let Some(a) = accept {
            h.insert(header::ACCEPT, HeaderValue::from_str(a).unwrap());
        }
        let mut q = HashMap::new();
        if let Some(f) = format {
            q.insert("format".to_string(), f.to_string());
        }
        negotiate(&h, &q)
    }

    #[test]
    fn accept_ranges() {
        assert_eq!(n(None, None).unwrap(), Encoding::Glb);
        assert_eq!(n(Some("*/*"), None).unwrap(), Encoding::Glb);
        assert_eq!(n(Some("model/*"), None).unwrap(), Encoding::Glb);
        assert_eq!(n(Some("model/gltf+json"), None).unwrap(), Encoding::Gltf);
        assert_eq!(n(Some("application/json"), None).unwrap(), Encoding::Json);
        assert_eq!(
            n(Some("text/html, application/*;q=0.5"), None).unwrap(),
            Encoding::Json
        );
        assert_eq!(
            n(Some("model/gltf-binary;q=0.2, application/json"), None).unwrap(),
            Encoding::Json
        );
        assert_eq!(
            n(Some("*/*, model/gltf-binary;q=0"), None).unwrap(),
            Encoding::Gltf
        );
        assert_eq!(
            n(Some("text/html"), None).unwrap_err().status,
            StatusCode::NOT_ACCEPTABLE
        );
        assert_eq!(n(Some("image/png"), Some("json")).unwrap(), Encoding::Json);
        assert_eq!(
            n(None, Some("obj")).unwrap_err().status,
            StatusCode::BAD_REQUEST
        );
    }
}
