//! Authentication middleware and the [`Tenant`] extractor. With
//! `auth_tokens` set, a request needs `Authorization: Bearer <token>` with a
//! configured token (else 401 problem+json with a `WWW-Authenticate`
//! challenge); the tenant it authenticates is put in the request's
//! extensions for the handlers, which pass it to every service call. Without
//! tokens every request is [`Tenant::NOBODY`].

use axum::extract::{FromRequestParts, Request, State};
use axum::http::request::Parts;
use axum::http::{header, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::{ApiError, AppState};
use crate::session::Tenant;

/// Check the bearer token (when authentication is on) and record the tenant.
pub async fn auth(State(st): State<AppState>, mut req: Request, next: Next) -> Response {
    let keys = &st.keys;
    let tenant = if keys.enabled() {
        let found = bearer(&req).and_then(|t| keys.identify(t));
        let Some(t) = found else {
            let mut e = ApiError::new(
                StatusCode::UNAUTHORIZED,
                "unauthorized",
                "this server needs Authorization: Bearer <token>",
            );
            e.challenge = true;
            return e.into_response();
        };
        t
    } else {
        Tenant::NOBODY
    };
    req.extensions_mut().insert(tenant);
    next.run(req).await
}

/// The token of an `Authorization: Bearer <token>` header (scheme in any case).
fn bearer(req: &Request) -> Option<&str> {
    let v = req.headers().get(header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, token) = v.trim().split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

/// The tenant [`auth`] recorded; a route without that layer is a bug,
/// answered 500 rather than served as nobody's.
impl<S: Send + Sync> FromRequestParts<S> for Tenant {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, ApiError> {
        parts
            .extensions
            .get::<Tenant>()
            .cloned()
            .ok_or_else(|| ApiError::internal("the request has no tenant"))
    }
}
