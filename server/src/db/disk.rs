//! The database's size on disk and the free space around it: sampled by `corral serve`
//! every few seconds into `/metrics` and the admin page's status, with a warning in the
//! log when the free space falls under `--min-free-disk`.

use std::collections::VecDeque;
use std::path::Path;
use std::time::{Duration, Instant};

/// The database file and its WAL, bytes (0 for a file that is not there).
pub fn db_bytes(db: &Path) -> u64 {
    let size = |p: &Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    let mut wal = db.as_os_str().to_owned();
    wal.push("-wal");
    size(db) + size(Path::new(&wal))
}

/// Free bytes for this user on the file system that holds `db` (its folder); None where
/// it cannot be read.
pub fn free_bytes(db: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let dir = match db.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid NUL-terminated path and `s` a valid out-pointer.
    if unsafe { libc::statvfs(c.as_ptr(), &mut s) } != 0 {
        return None;
    }
    Some(s.f_bavail as u64 * s.f_frsize as u64)
}

/// Database sizes over the last hour, for its growth per hour.
#[derive(Default)]
pub struct Growth {
    samples: VecDeque<(Instant, u64)>,
}

impl Growth {
    /// Adds a sample; returns bytes per hour over the window (up to an hour; None until
    /// it spans a minute).
    pub fn sample(&mut self, at: Instant, bytes: u64) -> Option<f64> {
        self.samples.push_back((at, bytes));
        while self.samples.len() > 2 && at.duration_since(self.samples[1].0) >= Duration::from_secs(3600) {
            self.samples.pop_front();
        }
        let (t0, b0) = *self.samples.front()?;
        let span = at.duration_since(t0).as_secs_f64();
        (span >= 60.0).then(|| (bytes as f64 - b0 as f64) * 3600.0 / span)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn growth_is_per_hour_over_the_last_hour() {
        let t0 = Instant::now();
        let mut g = Growth::default();
        assert_eq!(g.sample(t0, 1000), None);
        assert_eq!(g.sample(t0 + Duration::from_secs(30), 2000), None, "under a minute");
        assert_eq!(g.sample(t0 + Duration::from_secs(60), 2000), Some(60_000.0));
        // Two hours on, the window is the last hour only.
        for m in 2..=120u64 {
            g.sample(t0 + Duration::from_secs(60 * m), 2000 + 100 * m);
        }
        let rate = g.sample(t0 + Duration::from_secs(60 * 121), 2000 + 100 * 121).unwrap();
        assert!((rate - 6000.0).abs() < 1.0, "{rate}");
    }

    #[test]
    fn sizes_and_free_space_are_read() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("x.db");
        assert_eq!(db_bytes(&db), 0);
        std::fs::write(&db, [0u8; 100]).unwrap();
        std::fs::write(dir.path().join("x.db-wal"), [0u8; 20]).unwrap();
        assert_eq!(db_bytes(&db), 120);
        assert!(free_bytes(&db).is_some_and(|n| n > 0));
    }
}
