//! Lab admins: accounts (argon2id), login with HttpOnly SameSite=Strict session cookies,
//! CSRF tokens on every change, login rate limiting, and the audit log. Every admin
//! route takes an [`AdminSession`]; without a valid cookie it answers 401, and a change
//! without the session's `X-CSRF-Token` answers 403. The login limiter itself is app state
//! ([`crate::http::state::LoginLimiter`]).

use crate::db::Pool;
use crate::http::request::{secure_cookies, too_many};
use crate::http::state::{App, LOGIN_WINDOW, json_error as err, new_token, token_hash, unix_s};
use argon2::Argon2;
use argon2::password_hash::{PasswordHash, PasswordHasher, PasswordVerifier, SaltString, rand_core::OsRng};
use axum::Json;
use axum::extract::{FromRequestParts, State};
use axum::http::request::Parts;
use axum::http::{Method, StatusCode};
use axum::response::{IntoResponse, Response};
use axum_extra::extract::cookie::{Cookie, CookieJar, SameSite};
use std::sync::Arc;

/// Name of the session cookie.
pub const COOKIE: &str = "corral_admin";
/// Session lifetime.
pub const SESSION_S: f64 = 8.0 * 3600.0;

/// Appends to the audit log.
/// A write that fails is logged with what it would have recorded (the request it audits
/// has already happened or been refused, so it is not undone).
pub async fn audit(pool: &Pool, admin: Option<i64>, action: &str, detail: serde_json::Value) {
    if let Err(e) = crate::db::admin::audit(pool, admin, action, &detail).await {
        tracing::error!(action, admin, %detail, "the audit log could not be written: {e}");
    }
}

/// A logged-in admin (the extractor of every admin route).
#[derive(Clone, Debug)]
pub struct AdminSession {
    pub admin_id: i64,
    pub name: String,
    pub csrf: String,
}

impl FromRequestParts<Arc<App>> for AdminSession {
    type Rejection = Response;

    async fn from_request_parts(parts: &mut Parts, app: &Arc<App>) -> Result<Self, Self::Rejection> {
        let jar = CookieJar::from_headers(&parts.headers);
        let Some(cookie) = jar.get(COOKIE) else { return Err(err(StatusCode::UNAUTHORIZED, "log in first")) };
        let row =
            crate::db::admin::session(&app.pool, &token_hash(cookie.value())).await.map_err(crate::http::error::response)?;
        let Some(crate::db::admin::SessionRow { admin_id, name, csrf, expires_at }) = row else {
            return Err(err(StatusCode::UNAUTHORIZED, "log in first"));
        };
        if expires_at < unix_s() {
            return Err(err(StatusCode::UNAUTHORIZED, "your session has expired; log in again"));
        }
        if !matches!(parts.method, Method::GET | Method::HEAD) {
            let sent = parts.headers.get("x-csrf-token").and_then(|v| v.to_str().ok());
            if sent != Some(csrf.as_str()) {
                return Err(err(StatusCode::FORBIDDEN, "missing or wrong X-CSRF-Token"));
            }
        }
        Ok(AdminSession { admin_id, name, csrf })
    }
}

/// Login form.
pub use corral_protocol::http::LoginRequest as Login;

/// What unknown names are checked against, so that they cost the same work as real ones.
static DUMMY_HASH: std::sync::LazyLock<String> = std::sync::LazyLock::new(|| {
    let salt = SaltString::generate(&mut OsRng);
    Argon2::default().hash_password(b"no such admin, no such password", &salt).map(|h| h.to_string()).unwrap_or_default()
});

/// Computes the dummy hash ahead of the first login (on a blocking thread).
pub async fn warm_up() {
    let _ = tokio::task::spawn_blocking(|| DUMMY_HASH.len()).await;
}

/// Verifies a password on a blocking thread, at most [`crate::core::limits::ARGON2_CONCURRENCY`]
/// at once (argon2 takes tens of ms of a core and ~19 MiB; never on the I/O threads).
async fn verify(app: &App, hash: Option<String>, password: String) -> bool {
    let Ok(_permit) = app.argon2.acquire().await else { return false };
    let known = hash.is_some();
    let hash = hash.unwrap_or_else(|| DUMMY_HASH.clone());
    tokio::task::spawn_blocking(move || {
        // Below the rooms: a login burst must not take a tick's core (raising a thread's
        // niceness needs no privilege; the blocking pool's threads only do such work).
        // SAFETY: setpriority on the calling thread (PRIO_PROCESS with its tid) has no
        // memory effects.
        unsafe {
            libc::setpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t, 19);
        }
        PasswordHash::new(&hash).is_ok_and(|h| Argon2::default().verify_password(password.as_bytes(), &h).is_ok()) && known
    })
    .await
    .unwrap_or(false)
}

fn session_cookie(value: String, max_age_s: i64, secure: bool) -> Cookie<'static> {
    Cookie::build((COOKIE, value))
        .http_only(true)
        .same_site(SameSite::Strict)
        .secure(secure)
        .path("/")
        .max_age(time::Duration::seconds(max_age_s))
        .build()
}

/// `POST /api/admin/login`.
pub async fn login(
    State(app): State<Arc<App>>,
    peer: Option<axum::Extension<crate::core::limits::Peer>>,
    jar: CookieJar,
    body: Result<Json<Login>, axum::extract::rejection::JsonRejection>,
) -> Response {
    use crate::core::limits::{MAX_ADMIN_NAME_CHARS, MAX_PASSWORD_CHARS};
    let form = match body {
        Ok(Json(form)) => form,
        Err(e) => {
            return err(crate::http::request::rejection_status(&e), format!("send {{\"name\": ..., \"password\": ...}}: {e}"));
        }
    };
    // Bounded before anything is stored or hashed.
    if form.name.chars().count() > MAX_ADMIN_NAME_CHARS || form.password.chars().count() > MAX_PASSWORD_CHARS {
        return err(
            StatusCode::BAD_REQUEST,
            format!("names are at most {MAX_ADMIN_NAME_CHARS} characters, passwords at most {MAX_PASSWORD_CHARS}"),
        );
    }
    let addr = crate::http::request::peer(&peer);
    let admitted = app.login_limiter.lock().unwrap().admit(addr, &form.name, &app.config.limits);
    if let Err(why) = admitted {
        audit(&app.pool, None, "login_rate_limited", serde_json::json!({ "name": form.name, "address": addr.to_string() })).await;
        return too_many(LOGIN_WINDOW.as_secs(), why);
    }
    let row = match crate::db::admin::credentials(&app.pool, &form.name).await {
        Ok(row) => row,
        Err(e) => {
            // The attempt was not judged: it does not count against the budget.
            app.login_limiter.lock().unwrap().succeeded(addr, &form.name);
            return crate::http::error::response(e);
        }
    };
    let (admin_id, hash) = row.map_or((None, None), |c| (Some(c.id), Some(c.password_hash)));
    let ok = verify(&app, hash, form.password).await;
    let Some(admin_id) = admin_id.filter(|_| ok) else {
        audit(&app.pool, None, "login_failed", serde_json::json!({ "name": form.name, "address": addr.to_string() })).await;
        return err(StatusCode::UNAUTHORIZED, "wrong name or password");
    };
    app.login_limiter.lock().unwrap().succeeded(addr, &form.name);
    let token = new_token();
    let csrf = new_token();
    if let Err(e) = crate::db::admin::create_session(&app.pool, &token_hash(&token), admin_id, &csrf, unix_s() + SESSION_S).await
    {
        return crate::http::error::response(e);
    }
    audit(&app.pool, Some(admin_id), "login", serde_json::json!({ "name": form.name })).await;
    let jar = jar.add(session_cookie(token, SESSION_S as i64, secure_cookies(&app)));
    (jar, Json(corral_protocol::http::AdminMe { name: form.name, csrf })).into_response()
}

/// `POST /api/admin/logout`.
pub async fn logout(State(app): State<Arc<App>>, admin: AdminSession, jar: CookieJar) -> Response {
    if let Some(c) = jar.get(COOKIE) {
        // A session that cannot be deleted stays valid: say so rather than pretend.
        if let Err(e) = crate::db::admin::delete_session(&app.pool, &token_hash(c.value())).await {
            return crate::http::error::response(e);
        }
    }
    audit(&app.pool, Some(admin.admin_id), "logout", serde_json::json!({})).await;
    let jar = jar.add(session_cookie(String::new(), 0, secure_cookies(&app)));
    (jar, Json(corral_protocol::http::LoggedOut { ok: true })).into_response()
}

/// `GET /api/admin/me`: who is logged in, and the CSRF token to send with changes.
pub async fn me(admin: AdminSession) -> Response {
    Json(corral_protocol::http::AdminMe { name: admin.name, csrf: admin.csrf }).into_response()
}
