//! Entity tags of session answers: `ETag: "<revision>"`, and the one parser of
//! the `If-Match` (strong comparison) and `If-None-Match` (weak comparison)
//! lists (RFC 9110 §8.8.3, §13.1.1–2).

use axum::http::{header, HeaderMap, HeaderValue};

use super::error::ApiError;

/// The entity tag of a revision.
pub fn etag(revision: u64) -> HeaderValue {
    HeaderValue::try_from(format!("\"{revision}\"")).unwrap_or(HeaderValue::from_static("\"0\""))
}

/// One member of an entity-tag list: `Some((weak, revision))` for a tag of
/// ours (`"7"` or `W/"7"`), `None` for anything else.
fn tag(t: &str) -> Option<(bool, u64)> {
    let (weak, quoted) = match t.strip_prefix("W/") {
        Some(q) => (true, q),
        None => (false, t),
    };
    let inner = quoted.strip_prefix('"')?.strip_suffix('"')?;
    Some((weak, inner.parse().ok()?))
}

/// A precondition header's value.
enum Tags {
    Absent,
    /// `*`.
    Any,
    /// Each member parsed by [`tag`].
    List(Vec<Option<(bool, u64)>>),
    /// Not text.
    Malformed,
}

fn list(h: &HeaderMap, name: header::HeaderName) -> Tags {
    let Some(v) = h.get(name) else {
        return Tags::Absent;
    };
    match v.to_str().map(str::trim) {
        Err(_) => Tags::Malformed,
        Ok("*") => Tags::Any,
        Ok(s) => Tags::List(s.split(',').map(|t| tag(t.trim())).collect()),
    }
}

/// The revisions named by `If-Match`: `None` when absent or `*`, else the
/// strong tags of its list. Weak tags never match (strong comparison), so
/// they are left out. A member that is not an entity tag `"<revision>"` is a 400.
pub fn if_match(h: &HeaderMap) -> Result<Option<Vec<u64>>, ApiError> {
    let bad =
        || ApiError::bad_request("If-Match must be an entity tag \"<revision>\"").field("If-Match");
    match list(h, header::IF_MATCH) {
        Tags::Absent | Tags::Any => Ok(None),
        Tags::Malformed => Err(bad()),
        Tags::List(tags) => tags
            .into_iter()
            .filter_map(|t| match t {
                Some((false, r)) => Some(Ok(r)),
                Some((true, _)) => None,
                None => Some(Err(bad())),
            })
            .collect::<Result<Vec<u64>, ApiError>>()
            .map(Some),
    }
}

/// Whether `If-None-Match` names `revision` (weak comparison; `*` matches;
/// tags that are not ours never do).
pub fn not_modified(h: &HeaderMap, revision: u64) -> bool {
    match list(h, header::IF_NONE_MATCH) {
        Tags::Any => true,
        Tags::List(tags) => tags.into_iter().flatten().any(|(_, r)| r == revision),
        Tags::Absent | Tags::Malformed => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::StatusCode;

    fn h(name: header::HeaderName, v: &str) -> HeaderMap {
        let mut m = HeaderMap::new();
        m.insert(name, HeaderValue::from_str(v).unwrap());
        m
    }

    #[test]
    fn if_match_forms() {
        let im = |v: &str| if_match(&h(header::IF_MATCH, v));
        assert_eq!(if_match(&HeaderMap::new()).unwrap(), None);
        assert_eq!(im("\"7\"").unwrap(), Some(vec![7]));
        assert_eq!(im("\"0\", \"1\"").unwrap(), Some(vec![0, 1]));
        assert_eq!(im("W/\"3\"").unwrap(), Some(vec![]));
        assert_eq!(im("*").unwrap(), None);
        assert_eq!(im("7").unwrap_err().status, StatusCode::BAD_REQUEST);
        assert!(im("\"x\"").is_err());
    }

    #[test]
    fn if_none_match_forms() {
        let nm = |v: &str, r| not_modified(&h(header::IF_NONE_MATCH, v), r);
        assert!(!not_modified(&HeaderMap::new(), 3));
        assert!(nm("\"3\"", 3));
        assert!(nm("W/\"3\"", 3));
        assert!(nm("\"1\", \"3\"", 3));
        assert!(nm("*", 3));
        assert!(!nm("\"4\"", 3));
        assert!(!nm("\"abc\", 3", 3));
        assert_eq!(etag(12), HeaderValue::from_static("\"12\""));
    }
}
