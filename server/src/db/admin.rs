//! Admin accounts, their sessions, and the audit log.

use crate::Result;
use crate::db::store::now_iso;
use sqlx::SqlitePool;

/// A logged-in admin's session, found by the hash of its cookie.
#[derive(Debug, sqlx::FromRow)]
pub struct SessionRow {
    pub admin_id: i64,
    pub name: String,
    pub csrf: String,
    /// Unix seconds.
    pub expires_at: f64,
}

/// An account's id and password hash (PHC string).
#[derive(Debug, sqlx::FromRow)]
pub struct Credentials {
    pub id: i64,
    pub password_hash: String,
}

/// Sets `name`'s password hash, creating the account if there is none (one
/// transaction). True when it was created.
pub async fn set_password(pool: &SqlitePool, name: &str, hash: &str) -> Result<bool> {
    let mut tx = crate::db::begin_write(pool).await?;
    let existed: Option<(i64,)> =
        sqlx::query_as("SELECT id FROM admins WHERE name = ?").bind(name).fetch_optional(&mut *tx).await?;
    if existed.is_some() {
        sqlx::query("UPDATE admins SET password_hash = ? WHERE name = ?").bind(hash).bind(name).execute(&mut *tx).await?;
    } else {
        sqlx::query("INSERT INTO admins (name, password_hash, created_at) VALUES (?, ?, ?)")
            .bind(name)
            .bind(hash)
            .bind(now_iso())
            .execute(&mut *tx)
            .await?;
    }
    tx.commit().await?;
    Ok(existed.is_none())
}

/// The account called `name`, if any.
pub async fn credentials(pool: &SqlitePool, name: &str) -> Result<Option<Credentials>> {
    Ok(sqlx::query_as("SELECT id, password_hash FROM admins WHERE name = ?").bind(name).fetch_optional(pool).await?)
}

/// The session whose cookie hashes to `token_hash`.
pub async fn session(pool: &SqlitePool, token_hash: &str) -> Result<Option<SessionRow>> {
    Ok(sqlx::query_as(
        "SELECT a.id AS admin_id, a.name, s.csrf, s.expires_at FROM admin_sessions s JOIN admins a ON a.id = s.admin_id WHERE s.token_hash = ?",
    )
    .bind(token_hash)
    .fetch_optional(pool)
    .await?)
}

/// Records a new session.
pub async fn create_session(pool: &SqlitePool, token_hash: &str, admin_id: i64, csrf: &str, expires_at: f64) -> Result<()> {
    sqlx::query("INSERT INTO admin_sessions (token_hash, admin_id, csrf, created_at, expires_at) VALUES (?, ?, ?, ?, ?)")
        .bind(token_hash)
        .bind(admin_id)
        .bind(csrf)
        .bind(now_iso())
        .bind(expires_at)
        .execute(pool)
        .await?;
    Ok(())
}

/// Ends a session.
pub async fn delete_session(pool: &SqlitePool, token_hash: &str) -> Result<()> {
    sqlx::query("DELETE FROM admin_sessions WHERE token_hash = ?").bind(token_hash).execute(pool).await?;
    Ok(())
}

/// Appends to the audit log.
pub async fn audit(pool: &SqlitePool, admin: Option<i64>, action: &str, detail: &serde_json::Value) -> Result<()> {
    sqlx::query("INSERT INTO audit_log (admin_id, at, action, detail) VALUES (?, ?, ?, ?)")
        .bind(admin)
        .bind(now_iso())
        .bind(action)
        .bind(detail.to_string())
        .execute(pool)
        .await?;
    Ok(())
}
