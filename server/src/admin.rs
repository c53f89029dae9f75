//! Lab admins: accounts (argon2id), login with HttpOnly SameSite=Strict session cookies,
//! CSRF tokens on every change, login rate limiting, and the audit log. Every admin
//! route takes an [`AdminSession`]; without a valid cookie it answers 401, and a change
//! without the session's `X-CSRF-Token` answers 403.

use crate::app::{App, json_error as err, new_token, token_hash, unix_s};
use crate::store::now_iso;
use argon2::password_hash::{PasswordHash, PasswordHasher, PasswordVerifier, SaltString, rand_core::OsRng};
use argon2::Argon2;
use axum::extract::{FromRequestParts, State};
use axum::http::request::Parts;
use axum::http::{Method, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::Json;
use axum_extra::extract::cookie::{Cookie, CookieJar, SameSite};
use serde::Deserialize;
use sqlx::SqlitePool;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Name of the session cookie.
pub const COOKIE: &str = "corral_admin";
/// Session lifetime.
pub const SESSION_S: f64 = 8.0 * 3600.0;
/// Failed logins allowed per account name in [`LOGIN_WINDOW`].
pub const LOGIN_FAILURES: usize = 5;
/// Window of the login rate limit.
pub const LOGIN_WINDOW: Duration = Duration::from_secs(300);

/// Creates (or re-keys) an admin account.
pub async fn create_user(pool: &SqlitePool, name: &str, password: &str) -> anyhow::Result<bool> {
    if name.trim().is_empty() || name.len() > 64 {
        anyhow::bail!("the name must be 1 to 64 characters");
    }
    if password.chars().count() < 10 {
        anyhow::bail!("the password must be at least 10 characters");
    }
    let salt = SaltString::generate(&mut OsRng);
    let hash = Argon2::default().hash_password(password.as_bytes(), &salt).map_err(|e| anyhow::anyhow!("hashing: {e}"))?.to_string();
    let existed: Option<(i64,)> = sqlx::query_as("SELECT id FROM admins WHERE name = ?").bind(name).fetch_optional(pool).await?;
    if existed.is_some() {
        sqlx::query("UPDATE admins SET password_hash = ? WHERE name = ?").bind(&hash).bind(name).execute(pool).await?;
    } else {
        sqlx::query("INSERT INTO admins (name, password_hash, created_at) VALUES (?, ?, ?)").bind(name).bind(&hash).bind(now_iso()).execute(pool).await?;
    }
    audit(pool, None, if existed.is_some() { "admin_password_changed" } else { "admin_created" }, serde_json::json!({ "name": name })).await;
    Ok(existed.is_none())
}

/// Appends to the audit log.
pub async fn audit(pool: &SqlitePool, admin: Option<i64>, action: &str, detail: serde_json::Value) {
    let _ = sqlx::query("INSERT INTO audit_log (admin_id, at, action, detail) VALUES (?, ?, ?, ?)")
        .bind(admin)
        .bind(now_iso())
        .bind(action)
        .bind(detail.to_string())
        .execute(pool)
        .await;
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
        let row: Option<(i64, String, String, f64)> = sqlx::query_as(
            "SELECT a.id, a.name, s.csrf, s.expires_at FROM admin_sessions s JOIN admins a ON a.id = s.admin_id WHERE s.token_hash = ?",
        )
        .bind(token_hash(cookie.value()))
        .fetch_optional(&app.pool)
        .await
        .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, &e.to_string()))?;
        let Some((admin_id, name, csrf, expires)) = row else { return Err(err(StatusCode::UNAUTHORIZED, "log in first")) };
        if expires < unix_s() {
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
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Login {
    pub name: String,
    pub password: String,
}

/// Recent failed logins per account name.
#[derive(Default)]
pub struct LoginLimiter {
    failures: std::collections::HashMap<String, Vec<Instant>>,
}

impl LoginLimiter {
    fn blocked(&mut self, name: &str) -> bool {
        let now = Instant::now();
        let v = self.failures.entry(name.to_string()).or_default();
        v.retain(|t| now.duration_since(*t) < LOGIN_WINDOW);
        v.len() >= LOGIN_FAILURES
    }
    fn failed(&mut self, name: &str) {
        self.failures.entry(name.to_string()).or_default().push(Instant::now());
    }
}

fn session_cookie(value: String, max_age_s: i64) -> Cookie<'static> {
    Cookie::build((COOKIE, value))
        .http_only(true)
        .same_site(SameSite::Strict)
        .path("/")
        .max_age(time::Duration::seconds(max_age_s))
        .build()
}

/// `POST /api/admin/login`.
pub async fn login(State(app): State<Arc<App>>, jar: CookieJar, body: Result<Json<Login>, axum::extract::rejection::JsonRejection>) -> Response {
    let Ok(Json(form)) = body else { return err(StatusCode::BAD_REQUEST, "send {\"name\": ..., \"password\": ...}") };
    if app.login_limiter.lock().unwrap().blocked(&form.name) {
        audit(&app.pool, None, "login_rate_limited", serde_json::json!({ "name": form.name })).await;
        return err(StatusCode::TOO_MANY_REQUESTS, "too many failed logins; wait five minutes");
    }
    let row: Option<(i64, String)> = sqlx::query_as("SELECT id, password_hash FROM admins WHERE name = ?").bind(&form.name).fetch_optional(&app.pool).await.unwrap_or(None);
    let ok = row.as_ref().is_some_and(|(_, hash)| {
        PasswordHash::new(hash).is_ok_and(|h| Argon2::default().verify_password(form.password.as_bytes(), &h).is_ok())
    });
    let Some((admin_id, _)) = row.filter(|_| ok) else {
        app.login_limiter.lock().unwrap().failed(&form.name);
        audit(&app.pool, None, "login_failed", serde_json::json!({ "name": form.name })).await;
        return err(StatusCode::UNAUTHORIZED, "wrong name or password");
    };
    let token = new_token();
    let csrf = new_token();
    let _ = sqlx::query("INSERT INTO admin_sessions (token_hash, admin_id, csrf, created_at, expires_at) VALUES (?, ?, ?, ?, ?)")
        .bind(token_hash(&token))
        .bind(admin_id)
        .bind(&csrf)
        .bind(now_iso())
        .bind(unix_s() + SESSION_S)
        .execute(&app.pool)
        .await;
    audit(&app.pool, Some(admin_id), "login", serde_json::json!({ "name": form.name })).await;
    let jar = jar.add(session_cookie(token, SESSION_S as i64));
    (jar, Json(serde_json::json!({ "name": form.name, "csrf": csrf }))).into_response()
}

/// `POST /api/admin/logout`.
pub async fn logout(State(app): State<Arc<App>>, admin: AdminSession, jar: CookieJar) -> Response {
    if let Some(c) = jar.get(COOKIE) {
        let _ = sqlx::query("DELETE FROM admin_sessions WHERE token_hash = ?").bind(token_hash(c.value())).execute(&app.pool).await;
    }
    audit(&app.pool, Some(admin.admin_id), "logout", serde_json::json!({})).await;
    let jar = jar.add(session_cookie(String::new(), 0));
    (jar, Json(serde_json::json!({ "ok": true }))).into_response()
}

/// `GET /api/admin/me`: who is logged in, and the CSRF token to send with changes.
pub async fn me(admin: AdminSession) -> Response {
    Json(serde_json::json!({ "name": admin.name, "csrf": admin.csrf })).into_response()
}

/// Reads a password: from a terminal without echo, else the first line of stdin.
pub fn read_password() -> anyhow::Result<String> {
    use std::io::IsTerminal;
    if std::io::stdin().is_terminal() {
        let p = rpassword::prompt_password("password: ")?;
        let again = rpassword::prompt_password("again: ")?;
        if p != again {
            anyhow::bail!("the two passwords differ");
        }
        Ok(p)
    } else {
        let mut line = String::new();
        std::io::stdin().read_line(&mut line)?;
        Ok(line.trim_end_matches(['\n', '\r']).to_string())
    }
}

/// Marks a response as not for caches (admin data).
pub fn no_store(mut r: Response) -> Response {
    r.headers_mut().insert(header::CACHE_CONTROL, header::HeaderValue::from_static("no-store"));
    r
}
