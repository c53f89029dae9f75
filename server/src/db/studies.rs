//! Studies: the files admins create, and the demo study.

use crate::db::store::now_iso;

/// The demo study's id, creating it from `studies/demo.toml` on first start.
pub async fn ensure_demo_study(pool: &sqlx::SqlitePool) -> crate::Result<i64> {
    let existing: Option<(i64,)> =
        sqlx::query_as("SELECT id FROM studies WHERE source = 'demo.toml' ORDER BY id LIMIT 1").fetch_optional(pool).await?;
    if let Some((id,)) = existing {
        return Ok(id);
    }
    let (name, text) = crate::core::studies::SHIPPED[0];
    let study = crate::core::studies::StudyFile::parse(name, text).map_err(crate::Error::Invalid)?;
    let r = sqlx::query("INSERT INTO studies (name, source, file, seed, created_at) VALUES (?, ?, ?, ?, ?)")
        .bind(&study.name)
        .bind(name)
        .bind(text)
        .bind(study.seed as i64)
        .bind(now_iso())
        .execute(pool)
        .await?;
    Ok(r.last_insert_rowid())
}
