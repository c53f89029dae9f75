//! What the handlers share about a request and its answer: the caller's address, the
//! status of a body that is not the request, a 429 with `Retry-After`, whether cookies
//! are `Secure`, and `Cache-Control: no-store`. Below every handler and `routes`; names
//! only [`crate::http::state`].

use crate::core::limits::Peer;
use crate::http::state::App;
use axum::Extension;
use axum::http::{StatusCode, header};
use axum::response::Response;

/// The address of a request's connection (0.0.0.0 where the server was not started by
/// `corral serve`, whose accept loop hands each connection its [`Peer`]).
pub fn peer(p: &Option<Extension<Peer>>) -> std::net::IpAddr {
    p.as_ref().map_or(std::net::IpAddr::from([0, 0, 0, 0]), |Extension(p)| p.key())
}

/// 413 for a body over its limit, else 400 (a body that is not the request).
pub fn rejection_status(e: &axum::extract::rejection::JsonRejection) -> StatusCode {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE { StatusCode::PAYLOAD_TOO_LARGE } else { StatusCode::BAD_REQUEST }
}

/// A 429 with `Retry-After`.
pub fn too_many(retry_after_s: u64, msg: impl Into<String>) -> Response {
    let mut r = crate::http::state::json_error(StatusCode::TOO_MANY_REQUESTS, msg);
    if let Ok(v) = header::HeaderValue::from_str(&retry_after_s.to_string()) {
        r.headers_mut().insert(header::RETRY_AFTER, v);
    }
    r
}

/// Cookies are `Secure` when the server's public URL is HTTPS (`--public-url`).
pub fn secure_cookies(app: &App) -> bool {
    app.config.public_url.as_deref().is_some_and(|u| u.to_ascii_lowercase().starts_with("https://"))
}

/// Marks a response as not for caches (admin data).
pub fn no_store(mut r: Response) -> Response {
    r.headers_mut().insert(header::CACHE_CONTROL, header::HeaderValue::from_static("no-store"));
    r
}
