//! A database written by the release before compact tick chunks (main at fbcd629: one JSON
//! row per tick in `ticks`) converts when it is opened, and every export of it — tidy,
//! JSON lines, Unity, Parquet — equals what that release exported from it, at the log's
//! stated precision (1 mm, 0.001 rad, 1 mm/s). The fixture (`tests/fixtures/legacy-fbcd629/`)
//! was made by that release's own binary: `make.sh` there says how.

use corral_server::db::store::TICK_SCALE;
use corral_server::files::export::{Format, export};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/legacy-fbcd629")
}

/// Every file below `dir`, relative, sorted.
fn files(dir: &Path) -> Vec<String> {
    fn walk(d: &Path, base: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() { walk(&p, base, out) } else { out.push(p.strip_prefix(base).unwrap().to_string_lossy().to_string()) }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// How far two renderings of one value may be apart: the log's grid for the tick tables'
/// numbers (in degrees for headings, half that for a quaternion's components), nothing
/// for everything else.
fn tolerance(file: &str, column: &str) -> f64 {
    let grid = 0.5 / TICK_SCALE + 1e-9;
    let ticks = file.contains("_ticks") || file.starts_with("unity/") || file.ends_with(".jsonl");
    if !ticks {
        0.0
    } else if column.contains("heading_deg") {
        grid.to_degrees()
    } else if column.ends_with("q") {
        grid / 2.0 + 1e-7
    } else {
        grid
    }
}

/// Ticks of each trial, from the fixture's own `trials.csv`.
fn trial_ticks() -> &'static BTreeMap<String, f64> {
    static TICKS: std::sync::OnceLock<BTreeMap<String, f64>> = std::sync::OnceLock::new();
    TICKS.get_or_init(|| {
        let (h, rows) = csv_rows(&fixture().join("tidy/trials.csv"));
        let (id, ticks) = (h.iter().position(|c| c == "trial_id").unwrap(), h.iter().position(|c| c == "ticks").unwrap());
        rows.iter().map(|r| (r[id].clone(), r[ticks].parse().unwrap_or(0.0))).collect()
    })
}

fn same(file: &str, column: &str, a: &str, b: &str, at: &str, trial: Option<&str>) {
    if a == b {
        return;
    }
    let (Ok(x), Ok(y)) = (a.parse::<f64>(), b.parse::<f64>()) else {
        panic!("{file} {at} column {column}: `{a}` then, `{b}` now");
    };
    // A path's length sums its steps, each of whose ends may have moved by half a
    // millimetre in x and y: at most 2 x sqrt(2) x 0.5 mm a step (in practice it cancels).
    let tol = if column == "path_length_m" {
        let steps = trial.and_then(|t| trial_ticks().get(t)).copied().unwrap_or(0.0);
        steps * 2.0 * std::f64::consts::SQRT_2 * 0.5 / TICK_SCALE + 1e-9
    } else {
        tolerance(file, column)
    };
    assert!((x - y).abs() <= tol, "{file} {at} column {column}: {x} then, {y} now (tolerance {tol})");
}

fn same_json(file: &str, path: &str, a: &serde_json::Value, b: &serde_json::Value, at: &str) {
    use serde_json::Value;
    match (a, b) {
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{file} {at} {path}");
            for (i, (p, q)) in x.iter().zip(y).enumerate() {
                same_json(file, &format!("{path}[{i}]"), p, q, at);
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(x.keys().collect::<Vec<_>>(), y.keys().collect::<Vec<_>>(), "{file} {at} {path}");
            for (k, p) in x {
                same_json(file, &format!("{path}.{k}"), p, &y[k], at);
            }
        }
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            let tol = if path.starts_with(".herders") && path.ends_with("[2]") {
                0.5 / TICK_SCALE + 1e-9
            } else {
                tolerance(file, path)
            };
            assert!((x - y).abs() <= tol, "{file} {at} {path}: {x} then, {y} now");
        }
        _ => assert_eq!(a, b, "{file} {at} {path}"),
    }
}

fn csv_rows(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut r = csv::ReaderBuilder::new().has_headers(true).from_path(path).unwrap();
    let header = r.headers().unwrap().iter().map(str::to_string).collect();
    let rows = r.records().map(|x| x.unwrap().iter().map(str::to_string).collect()).collect();
    (header, rows)
}

fn parquet_rows(path: &Path) -> Vec<BTreeMap<String, String>> {
    use parquet::file::reader::{FileReader, SerializedFileReader};
    let reader = SerializedFileReader::try_from(std::fs::File::open(path).unwrap()).unwrap();
    reader
        .get_row_iter(None)
        .unwrap()
        .map(|row| row.unwrap().get_column_iter().map(|(k, v)| (k.clone(), v.to_string())).collect())
        .collect()
}

fn compare(file: &str, then: &Path, now: &Path) {
    if file.ends_with(".csv") {
        let ((ha, ra), (hb, rb)) = (csv_rows(then), csv_rows(now));
        // Every column of then is still there, in its order; a column added since (the
        // codebook says what it is) is allowed.
        let at: Vec<usize> =
            ha.iter().map(|c| hb.iter().position(|d| d == c).unwrap_or_else(|| panic!("{file}: column {c} gone"))).collect();
        assert!(at.windows(2).all(|w| w[0] < w[1]), "{file}: columns reordered: {ha:?} then, {hb:?} now");
        assert_eq!(ra.len(), rb.len(), "{file}: rows");
        for (i, (a, b)) in ra.iter().zip(&rb).enumerate() {
            let trial = ha.iter().position(|c| c == "trial_id").map(|k| a[k].as_str());
            for (k, col) in ha.iter().enumerate() {
                same(file, col, &a[k], &b[at[k]], &format!("row {}", i + 1), trial);
            }
        }
    } else if file.ends_with(".jsonl") {
        let (a, b) = (std::fs::read_to_string(then).unwrap(), std::fs::read_to_string(now).unwrap());
        assert_eq!(a.lines().count(), b.lines().count(), "{file}: lines");
        for (i, (x, y)) in a.lines().zip(b.lines()).enumerate() {
            let (x, y): (serde_json::Value, serde_json::Value) =
                (serde_json::from_str(x).unwrap(), serde_json::from_str(y).unwrap());
            same_json(file, "", &x, &y, &format!("line {}", i + 1));
        }
    } else if file.ends_with(".parquet") {
        let (a, b) = (parquet_rows(then), parquet_rows(now));
        assert_eq!(a.len(), b.len(), "{file}: rows");
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!(x.keys().all(|k| y.contains_key(k)), "{file}: columns {:?} then, {:?} now", x.keys(), y.keys());
            let trial = x.get("trial_id").map(String::as_str);
            for (k, v) in x {
                same(file, k, v, &y[k], &format!("row {}", i + 1), trial);
            }
        }
    } else {
        panic!("{file}: a file this test does not know how to compare");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_database_of_the_release_before_chunks_converts_and_exports_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("corral.db");
    std::fs::copy(fixture().join("corral.db"), &db).unwrap();
    let rows = {
        let old =
            sqlx::SqlitePool::connect(&format!("sqlite://{}?mode=ro", fixture().join("corral.db").display())).await.unwrap();
        let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM ticks").fetch_one(&old).await.unwrap();
        old.close().await;
        n
    };
    assert!(rows > 500, "the fixture holds a real log: {rows} tick rows");
    let pool = corral_server::db::store::open(&db).await.unwrap();
    let (legacy,): (i64,) =
        sqlx::query_as("SELECT COUNT(*) FROM sqlite_master WHERE name = 'ticks'").fetch_one(&pool).await.unwrap();
    assert_eq!(legacy, 0, "the old table is converted and dropped");
    let (chunked,): (i64,) = sqlx::query_as("SELECT SUM(n_ticks) FROM tick_chunks").fetch_one(&pool).await.unwrap();
    assert_eq!(chunked, rows, "every tick row is in a chunk");
    // Opening it again converts nothing more.
    pool.close().await;
    let pool = corral_server::db::store::open(&db).await.unwrap();
    assert_eq!(corral_server::db::store::convert_tick_rows(&pool).await.unwrap(), 0);
    let mut compared = 0;
    for (format, name) in
        [(Format::Tidy, "tidy"), (Format::Jsonl, "jsonl"), (Format::Unity, "unity"), (Format::Parquet, "parquet")]
    {
        let out = dir.path().join(name);
        export(&pool, &[], None, format, &out).await.unwrap();
        let then = fixture().join(name);
        // The codebook says more now (the precision); its tables are the same.
        let keep = |f: &String| !f.starts_with("codebook.");
        let (a, mut b): (Vec<String>, Vec<String>) =
            (files(&then).into_iter().filter(keep).collect(), files(&out).into_iter().filter(keep).collect());
        // Tables added since that release (`attention`): in the export, with nothing from
        // the old log.
        let added = b.iter().position(|f| f.starts_with("attention.")).unwrap_or_else(|| panic!("{name}: attention is written"));
        let f = b.remove(added);
        if f.ends_with(".csv") {
            let text = std::fs::read_to_string(out.join(&f)).unwrap();
            assert_eq!(text.lines().count(), 1, "{name}/{f}: its header only");
        }
        assert_eq!(a, b, "{name}: the same files");
        for f in &a {
            compare(f, &then.join(f), &out.join(f));
            compared += 1;
        }
    }
    assert!(compared >= 20, "{compared} files compared");
    pool.close().await;
}

/// A conversion cut off halfway — the old table still there with one trial's rows, the
/// other trials already in chunks, as a crash between two of its transactions leaves it —
/// finishes on the next open, and writes that trial once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_interrupted_conversion_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("corral.db");
    std::fs::copy(fixture().join("corral.db"), &db).unwrap();
    let pool = corral_server::db::store::open(&db).await.unwrap();
    let before: Vec<(i64, i64)> =
        sqlx::query_as("SELECT trial_id, SUM(n_ticks) FROM tick_chunks GROUP BY trial_id ORDER BY trial_id")
            .fetch_all(&pool)
            .await
            .unwrap();
    assert!(before.len() >= 2, "{before:?}");
    // Put one trial back the old way (and drop its chunks), then open again.
    let (trial, n) = before[0];
    let ticks = corral_server::db::store::trial_ticks(&pool, trial).await.unwrap();
    sqlx::query(
        "CREATE TABLE ticks (trial_id INTEGER NOT NULL REFERENCES trials(id), tick INTEGER NOT NULL, herders TEXT NOT NULL, \
         targets TEXT NOT NULL, time_s REAL, PRIMARY KEY (trial_id, tick)) WITHOUT ROWID",
    )
    .execute(&pool)
    .await
    .unwrap();
    for t in &ticks {
        sqlx::query("INSERT INTO ticks (trial_id, tick, herders, targets, time_s) VALUES (?, ?, ?, ?, ?)")
            .bind(trial)
            .bind(t.tick as i64)
            .bind(serde_json::to_string(&t.herders).unwrap())
            .bind(serde_json::to_string(&t.targets).unwrap())
            .bind(t.time_s)
            .execute(&pool)
            .await
            .unwrap();
    }
    sqlx::query("DELETE FROM tick_chunks WHERE trial_id = ?").bind(trial).execute(&pool).await.unwrap();
    pool.close().await;
    let pool = corral_server::db::store::open(&db).await.unwrap();
    let after: Vec<(i64, i64)> =
        sqlx::query_as("SELECT trial_id, SUM(n_ticks) FROM tick_chunks GROUP BY trial_id ORDER BY trial_id")
            .fetch_all(&pool)
            .await
            .unwrap();
    assert_eq!(after, before, "the resumed conversion wrote trial {trial}'s {n} ticks once");
    assert_eq!(corral_server::db::store::trial_ticks(&pool, trial).await.unwrap(), ticks);
    assert_eq!(corral_server::db::store::logged_ticks(&pool, trial).await.unwrap(), n, "its trial_log row is right");
    pool.close().await;
}
