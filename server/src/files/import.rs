//! `corral import`: recordings in the original Unity layout into the database, as
//! trials of an `imported` room, so old data can be replayed and analysed beside new.
//!
//! Each file is one transaction ([`crate::db::import`]), keyed by the SHA-256 of its
//! bytes: importing it again is a no-op, a failed file leaves nothing behind and the
//! others still go in. Ids come from the file's shared allocator
//! ([`crate::db::store::reserve_ids`]), so a server may be writing to the same database
//! meanwhile. Times are the recording's own (`time` per row, kept with
//! each tick); the outcome is what the data shows: `contained` if every cow is contained
//! in the last row, else what a Corral export put in the file name (`…_timeout.csv`,
//! `…_interrupted.csv`), else `not_contained` (an original recording does not say whether
//! its trial timed out or was stopped); the time limit is not known.

use crate::db::Pool;
use crate::db::import::NewImport;
use crate::{Error, Result};
use sha2::Digest;

pub use crate::db::import::Imported;

/// Largest recording file read (an hour at 50 Hz of five cows and two herders is ~60 MB).
pub const MAX_RECORDING_BYTES: u64 = 256 << 20;

/// `trialIdentifierNN` and `trialOrderNN` from an original file name.
fn ids_from_name(name: &str) -> (i64, i64) {
    let grab = |key: &str| {
        name.find(key).and_then(|i| {
            let digits: String = name[i + key.len()..].chars().take_while(char::is_ascii_digit).collect();
            digits.parse().ok()
        })
    };
    (grab("trialIdentifier").unwrap_or(0), grab("trialOrder").map_or(0, |o: i64| (o - 1).max(0)))
}

/// The outcome a Corral export wrote into a file's name (`…_timeout.csv`), if any.
fn outcome_from_name(name: &str) -> Option<&'static str> {
    let stem = name.strip_suffix(".csv").unwrap_or(name);
    ["timeout", "interrupted", "running"].into_iter().find(|o| stem.strip_suffix(o).is_some_and(|s| s.ends_with('_')))
}

/// Imports one recording in one transaction ([`crate::db::import::insert`]). A file
/// that is not a recording is [`crate::Error::Invalid`], naming the file (and the line and
/// column), and writes nothing.
pub async fn import_file(pool: &Pool, name: &str, bytes: &[u8]) -> Result<Imported> {
    let sha = hex::encode(sha2::Sha256::digest(bytes));
    let text = std::str::from_utf8(bytes).map_err(|e| Error::invalid(format!("{name}: not UTF-8 text: {e}")))?;
    let dt = corral_sim::WorldParams::default().dt;
    // Parse before touching the database: a broken file changes nothing.
    let rec = crate::files::unity::parse(name, text, dt)?;
    let kind = if rec.kinds.iter().all(|k| k == "human") {
        if rec.kinds.len() == 1 { "solo" } else { "human-human" }
    } else if rec.kinds.iter().all(|k| k == "artificial") {
        "aa-aa"
    } else {
        "human-aa"
    };
    let (cond, order) = ids_from_name(name);
    let all_in = rec.targets.last().is_some_and(|ts| !ts.is_empty() && ts.iter().all(|t| t.4));
    let duration = rec.times.last().copied().unwrap_or(0.0) - rec.times.first().copied().unwrap_or(0.0);
    let rows = rec.herders.into_iter().zip(rec.targets).zip(rec.times).map(|((h, t), time)| (h, t, time)).collect();
    crate::db::import::insert(
        pool,
        NewImport {
            sha256: sha,
            file_name: name.to_string(),
            recorded_kind: kind.to_string(),
            kinds: rec.kinds,
            condition_trial_id: cond,
            trial_index: order,
            outcome: if all_in { "contained" } else { outcome_from_name(name).unwrap_or("not_contained") }.to_string(),
            duration_s: duration,
            rows,
        },
    )
    .await
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh database file under the temporary folder, removed on drop.
    struct TempDb(std::path::PathBuf);

    impl TempDb {
        fn new(name: &str) -> Self {
            let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos();
            TempDb(std::env::temp_dir().join(format!("corral-{name}-{}-{nanos}.db", std::process::id())))
        }
    }

    impl Drop for TempDb {
        fn drop(&mut self) {
            for ext in ["", "-wal", "-shm"] {
                match std::fs::remove_file(format!("{}{ext}", self.0.display())) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                        eprintln!("cannot remove {}{ext}: {e}", self.0.display())
                    }
                    _ => {}
                }
            }
        }
    }

    async fn counts(pool: &Pool) -> [i64; 5] {
        let mut out = [0; 5];
        for (i, t) in ["rooms", "seats", "trials", "tick_chunks", "imports"].iter().enumerate() {
            let (n,): (i64,) = sqlx::query_as(&format!("SELECT COUNT(*) FROM {t}")).fetch_one(pool).await.unwrap();
            out[i] = n;
        }
        out
    }

    const HEADER: &str =
        "p0x,p0y,p0z,p0xq,p0yq,p0zq,p0wq,t0x,t0y,t0z,t0xq,t0yq,t0zq,t0wq,t0xv,t0yv,t0zv,t0ct,t0run,cZxpos,cZy,cZz,time";

    #[test]
    fn a_corral_export_s_outcome_is_read_from_its_name() {
        let n = |s| outcome_from_name(s);
        assert_eq!(n("FirstPersonHerding_session3__trialIdentifier01_trialOrder02_trial7_timeout.csv"), Some("timeout"));
        assert_eq!(n("unity/x_trial7_interrupted.csv"), Some("interrupted"));
        assert_eq!(n("FirstPersonHerding_session4234__trialIdentifier03_trialOrder02_2024228_95452.csv"), None);
        assert_eq!(n("x_notimeout.csv"), None);
    }

    #[tokio::test]
    async fn a_broken_recording_is_invalid_names_its_file_and_line_and_writes_nothing() {
        let db = TempDb::new("import");
        let pool = crate::db::store::open(&db.0).await.unwrap();
        let good = format!(
            "{HEADER}\n1,1,2,0,0,0,1,5,0.5,6,0,0,0,1,0,0,0,False,False,0,0.2,0,0.0\n1.5,1,2,0,0,0,1,5,0.5,6,0,0,0,1,0,0,0,True,True,0,0.2,0,0.02\n"
        );
        let got = import_file(&pool, "good.csv", good.as_bytes()).await.unwrap();
        assert!(matches!(got, Imported::Trial { ticks: 2, .. }), "{got:?}");
        let before = counts(&pool).await;
        // One chunk holds the two ticks.
        assert_eq!(before, [1, 1, 1, 1, 1]);
        let broken = [
            (
                "number.csv",
                format!(
                    "{HEADER}\n1,1,2,0,0,0,1,5,0.5,6,0,0,0,1,0,0,0,False,False,0,0.2,0,0.0\n1,1,oops,0,0,0,1,5,0.5,6,0,0,0,1,0,0,0,False,False,0,0.2,0,0.02\n"
                ),
                "number.csv:3: column p0z (`oops`) is not a number",
            ),
            (
                "flag.csv",
                format!("{HEADER}\n1,1,2,0,0,0,1,5,0.5,6,0,0,0,1,0,0,0,maybe,False,0,0.2,0,0.0\n"),
                "flag.csv:2: column t0ct (`maybe`) is not True/False",
            ),
            ("column.csv", "p0x,p0y,p0xq,p0yq,time\n1,1,0,0,0\n".to_string(), "column.csv: column p0z missing"),
            ("empty.csv", String::new(), "empty.csv: empty file"),
        ];
        for (name, text, want) in broken {
            match import_file(&pool, name, text.as_bytes()).await {
                Err(Error::Invalid(msg)) => assert!(msg.contains(want), "{name}: {msg}"),
                other => panic!("{name}: {other:?}"),
            }
            assert_eq!(counts(&pool).await, before, "{name}: nothing written");
        }
        match import_file(&pool, "latin1.csv", b"p0x,\xff\n").await {
            Err(Error::Invalid(msg)) => assert!(msg.starts_with("latin1.csv: not UTF-8 text"), "{msg}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(counts(&pool).await, before);
        // The same good bytes again: a no-op.
        let again = import_file(&pool, "good-copy.csv", good.as_bytes()).await.unwrap();
        assert!(matches!(again, Imported::AlreadyImported { trial_id: Some(_), .. }), "{again:?}");
        assert_eq!(counts(&pool).await, before);
    }
}
