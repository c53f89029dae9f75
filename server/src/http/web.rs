//! The web client embedded at build time (`build.rs`): served at `/` when `corral serve`
//! has no `--web` folder with an `index.html`, so the binary works from any directory.
//! Unknown paths get `index.html` (the client routes `/play`, `/p/...`, `/admin`); files
//! under `assets/` carry content hashes in their names and are cached for a year.

use axum::http::{HeaderValue, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};

include!(concat!(env!("OUT_DIR"), "/web_assets.rs"));

/// Whether the binary was built with the web client in it.
pub fn embedded() -> bool {
    WEB_ASSETS.iter().any(|(p, _)| *p == "index.html")
}

fn content_type(path: &str) -> &'static str {
    match path.rsplit('.').next().unwrap_or("") {
        "html" => "text/html; charset=utf-8",
        "js" | "mjs" => "text/javascript; charset=utf-8",
        "css" => "text/css; charset=utf-8",
        "json" => "application/json",
        "svg" => "image/svg+xml",
        "png" => "image/png",
        "ico" => "image/x-icon",
        "wasm" => "application/wasm",
        "woff2" => "font/woff2",
        _ => "application/octet-stream",
    }
}

/// Serves one embedded file (the fallback route).
pub async fn serve(uri: Uri) -> Response {
    let path = uri.path().trim_start_matches('/');
    let found = WEB_ASSETS.iter().find(|(p, _)| *p == path);
    let (name, bytes) = match found {
        Some(f) => *f,
        // A missing asset is a 404; any other path is a client route.
        None if path.starts_with("assets/") => return StatusCode::NOT_FOUND.into_response(),
        None => match WEB_ASSETS.iter().find(|(p, _)| *p == "index.html") {
            Some(f) => *f,
            None => return StatusCode::NOT_FOUND.into_response(),
        },
    };
    let mut r = bytes.into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type(name)));
    let cache = if name.starts_with("assets/") { "public, max-age=31536000, immutable" } else { "no-cache" };
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static(cache));
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn serves_files_client_routes_and_404s_for_missing_assets() {
        if !embedded() {
            eprintln!("built without web-client/dist: nothing embedded to serve");
            return;
        }
        for path in ["/", "/play", "/p/0123"] {
            let r = serve(path.parse().unwrap()).await;
            assert_eq!(r.status(), StatusCode::OK);
            assert_eq!(r.headers()[header::CONTENT_TYPE], "text/html; charset=utf-8", "{path}");
        }
        let asset = WEB_ASSETS.iter().find(|(p, _)| p.ends_with(".js")).expect("a script").0;
        let r = serve(format!("/{asset}").parse().unwrap()).await;
        assert_eq!(r.headers()[header::CONTENT_TYPE], "text/javascript; charset=utf-8");
        assert!(r.headers()[header::CACHE_CONTROL].to_str().unwrap().contains("immutable"));
        assert_eq!(serve("/assets/nope.js".parse().unwrap()).await.status(), StatusCode::NOT_FOUND);
    }
}
