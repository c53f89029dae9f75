//! `corral admin`: accounts for the admin pages, made on the server's machine.

use argon2::Argon2;
use argon2::password_hash::{PasswordHasher, SaltString, rand_core::OsRng};

/// Creates (or re-keys) an admin account.
pub async fn create_user(pool: &sqlx::SqlitePool, name: &str, password: &str) -> anyhow::Result<bool> {
    if name.trim().is_empty() || name.len() > 64 {
        anyhow::bail!("the name must be 1 to 64 characters");
    }
    if password.chars().count() < 10 {
        anyhow::bail!("the password must be at least 10 characters");
    }
    let salt = SaltString::generate(&mut OsRng);
    let hash =
        Argon2::default().hash_password(password.as_bytes(), &salt).map_err(|e| anyhow::anyhow!("hashing: {e}"))?.to_string();
    let created = crate::db::admin::set_password(pool, name, &hash).await?;
    crate::http::admin::audit(
        pool,
        None,
        if created { "admin_created" } else { "admin_password_changed" },
        serde_json::json!({ "name": name }),
    )
    .await;
    Ok(created)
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
