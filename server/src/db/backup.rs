//! Online backup: a consistent copy of the database while a server keeps writing to it.
//!
//! `VACUUM INTO` a temporary file beside the target, in one read transaction of its own
//! (in WAL mode the writer is not held up: readers never block it), then
//! `PRAGMA integrity_check` on the copy, then a rename into place: the target is either a
//! whole, checked copy or absent. The source is opened without migrating it (a newer
//! `corral backup` never changes the schema under an older running server).

use crate::{Error, Result};
use sqlx::Connection;
use sqlx::sqlite::{SqliteConnectOptions, SqliteConnection};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What a backup wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct Backup {
    /// The copy.
    pub path: PathBuf,
    /// Its size, bytes.
    pub bytes: u64,
    /// How long it took, s.
    pub seconds: f64,
}

/// The temporary name a backup is written under until it is checked.
fn partial(out: &Path) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    out.with_file_name(name)
}

/// Copies the database at `src` to `out` (replaced if it exists) while other
/// connections may write to `src`. `progress(bytes written, bytes expected)` is called
/// about ten times a second from the calling task.
pub async fn backup(src: &Path, out: &Path, mut progress: impl FnMut(u64, u64)) -> Result<Backup> {
    let started = Instant::now();
    if !src.is_file() {
        return Err(Error::NotFound(format!("no database at {}", src.display())));
    }
    let opts = SqliteConnectOptions::new().filename(src).create_if_missing(false).busy_timeout(Duration::from_secs(10));
    let mut conn = SqliteConnection::connect_with(&opts).await?;
    let (pages, free, page_size): (i64, i64, i64) =
        sqlx::query_as("SELECT (SELECT page_count FROM pragma_page_count), (SELECT freelist_count FROM pragma_freelist_count), (SELECT page_size FROM pragma_page_size)")
            .fetch_one(&mut conn)
            .await?;
    let expected = ((pages - free).max(0) * page_size) as u64;
    let tmp = partial(out);
    remove_if_there(&tmp)?;
    // Removes the partial copy however this ends early: an error, or the task dropped (a
    // server shutting down mid-backup).
    struct Partial<'a>(&'a Path, bool);
    impl Drop for Partial<'_> {
        fn drop(&mut self) {
            if !self.1 {
                let _ = std::fs::remove_file(self.0);
            }
        }
    }
    let mut guard = Partial(&tmp, false);
    let target = tmp.to_str().ok_or_else(|| Error::Invalid(format!("{}: not a UTF-8 path", tmp.display())))?.to_string();
    let done = {
        let copy = sqlx::query("VACUUM INTO ?").bind(target).execute(&mut conn);
        tokio::pin!(copy);
        let mut tick = tokio::time::interval(Duration::from_millis(100));
        loop {
            tokio::select! {
                r = &mut copy => break r,
                _ = tick.tick() => progress(std::fs::metadata(&tmp).map(|m| m.len()).unwrap_or(0), expected),
            }
        }
    };
    conn.close().await?;
    done?;
    // The copy is checked before it takes the target's name.
    let mut check = SqliteConnection::connect_with(&SqliteConnectOptions::new().filename(&tmp).read_only(true)).await?;
    let verdict: Vec<(String,)> = sqlx::query_as("PRAGMA integrity_check").fetch_all(&mut check).await?;
    check.close().await?;
    if verdict.len() != 1 || verdict[0].0 != "ok" {
        return Err(Error::Invalid(format!(
            "the copy of {} failed its integrity check: {}",
            src.display(),
            verdict.iter().map(|v| v.0.as_str()).take(5).collect::<Vec<_>>().join("; ")
        )));
    }
    guard.1 = true;
    std::fs::rename(&tmp, out).map_err(|e| Error::io(format!("rename {} to {}", tmp.display(), out.display()), e))?;
    let bytes = std::fs::metadata(out).map_err(|e| Error::io(out.display(), e))?.len();
    progress(bytes, bytes);
    Ok(Backup { path: out.to_path_buf(), bytes, seconds: started.elapsed().as_secs_f64() })
}

fn remove_if_there(p: &Path) -> Result<()> {
    match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(format!("remove {}", p.display()), e)),
        _ => Ok(()),
    }
}

/// The name of a scheduled backup taken at `at` (UTC): `corral-20261224T031500Z.db`, so
/// names sort by time.
pub fn scheduled_name(at: time::OffsetDateTime) -> String {
    let t = at.to_offset(time::UtcOffset::UTC);
    format!(
        "corral-{:04}{:02}{:02}T{:02}{:02}{:02}Z.db",
        t.year(),
        u8::from(t.month()),
        t.day(),
        t.hour(),
        t.minute(),
        t.second()
    )
}

/// Removes the oldest scheduled backups in `dir` (names from [`scheduled_name`]) until
/// `keep` are left; returns those removed. Other files are left alone.
pub fn prune_scheduled(dir: &Path, keep: usize) -> Result<Vec<PathBuf>> {
    let mut ours: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir.display(), e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.len() == "corral-20261224T031500Z.db".len() && n.starts_with("corral-") && n.ends_with("Z.db"))
        })
        .collect();
    ours.sort();
    let excess = ours.len().saturating_sub(keep);
    let gone: Vec<PathBuf> = ours.into_iter().take(excess).collect();
    for p in &gone {
        std::fs::remove_file(p).map_err(|e| Error::io(format!("remove {}", p.display()), e))?;
    }
    Ok(gone)
}
