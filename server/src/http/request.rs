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

/// Bytes of an oversized body read and thrown away before the 413 goes out, so that the
/// client, still sending, reads the answer instead of a connection reset; past this (or
/// [`DRAIN_FOR`]) the connection is closed after the answer.
pub const MAX_DRAIN_BYTES: u64 = 8 * 1024 * 1024;
/// How long an oversized body is drained at most.
pub const DRAIN_FOR: std::time::Duration = std::time::Duration::from_secs(5);

/// The body limit of a path: the admin's API takes study and condition files.
pub fn body_limit(path: &str) -> usize {
    use crate::core::limits::{MAX_ADMIN_BODY_BYTES, MAX_BODY_BYTES};
    if path.starts_with("/api/admin/") { MAX_ADMIN_BODY_BYTES } else { MAX_BODY_BYTES }
}

/// Middleware: a request whose `Content-Length` is over its route's limit gets 413 on every
/// route, before any handler, with `Connection: close`, after its body is drained (up to
/// [`MAX_DRAIN_BYTES`] within [`DRAIN_FOR`]). Bodies without a length are bounded by the
/// extractors (`DefaultBodyLimit`), whose 413 the handlers pass on ([`rejection_status`]).
pub async fn bound_body(req: axum::extract::Request, next: axum::middleware::Next) -> Response {
    let limit = body_limit(req.uri().path());
    let length = req.headers().get(header::CONTENT_LENGTH).and_then(|v| v.to_str().ok()).and_then(|v| v.parse::<u64>().ok());
    let Some(length) = length.filter(|&n| n > limit as u64) else { return next.run(req).await };
    if length <= MAX_DRAIN_BYTES {
        use futures_util::StreamExt;
        let mut body = req.into_body().into_data_stream();
        let _ = tokio::time::timeout(DRAIN_FOR, async {
            let mut read = 0u64;
            while let Some(Ok(chunk)) = body.next().await {
                read += chunk.len() as u64;
                if read > MAX_DRAIN_BYTES {
                    break;
                }
            }
        })
        .await;
    }
    let mut r = crate::http::state::json_error(
        StatusCode::PAYLOAD_TOO_LARGE,
        format!("the request body is {length} bytes; the limit here is {limit} (length limit exceeded)"),
    );
    r.headers_mut().insert(header::CONNECTION, header::HeaderValue::from_static("close"));
    r
}
