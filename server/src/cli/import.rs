//! `corral import`: recordings in the original Unity layout into the database
//! ([`crate::files::import`]), one JSON line per file.

use crate::files::import::{MAX_RECORDING_BYTES, import_file};
use anyhow::Context;
use clap::Args;
use std::path::{Path, PathBuf};

/// Arguments of `corral import`.
#[derive(Args, Debug)]
pub struct ImportArgs {
    /// The SQLite file (created if missing). A running server may be using it.
    #[arg(long, default_value = "./corral.db")]
    pub db: PathBuf,
    /// Recording files (original FirstPersonHerding CSV layout) or folders of them
    /// (every `*.csv` below, in name order).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
}

/// The files named: files as given, folders walked for `*.csv` (sorted).
fn expand(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> anyhow::Result<()> {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
            .and_then(|d| d.map(|e| e.map(|e| e.path())).collect())
            .with_context(|| format!("cannot read {}", dir.display()))?;
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, out)?;
            } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")) {
                out.push(p);
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() { walk(p, &mut out)? } else { out.push(p.clone()) }
    }
    Ok(out)
}

/// Runs `corral import`: one JSON line per file; a file that cannot be imported is
/// reported and the others still go in; the exit status says whether any failed.
pub async fn run(args: ImportArgs) -> anyhow::Result<()> {
    let pool = crate::db::store::open(&args.db).await?;
    let files = expand(&args.files)?;
    let bar = indicatif::ProgressBar::new(files.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} files {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut failed = 0;
    for f in &files {
        let name = f.file_name().map_or_else(|| f.display().to_string(), |n| n.to_string_lossy().to_string());
        let result = match std::fs::metadata(f) {
            Ok(m) if m.len() > MAX_RECORDING_BYTES => {
                Err(anyhow::anyhow!("{name}: {} bytes; the limit is {MAX_RECORDING_BYTES}", m.len()))
            }
            Ok(_) => match std::fs::read(f) {
                Ok(bytes) => import_file(&pool, &name, &bytes).await.map_err(anyhow::Error::from),
                Err(e) => Err(anyhow::anyhow!("cannot read {}: {e}", f.display())),
            },
            Err(e) => Err(anyhow::anyhow!("cannot read {}: {e}", f.display())),
        };
        let line = match result {
            Ok(r) => {
                let mut v = serde_json::to_value(&r)?;
                v["file"] = serde_json::json!(name);
                v
            }
            Err(e) => {
                failed += 1;
                serde_json::json!({ "file": name, "status": "failed", "error": format!("{e:#}") })
            }
        };
        bar.suspend(|| println!("{line}"));
        bar.inc(1);
    }
    bar.finish_and_clear();
    if failed > 0 {
        anyhow::bail!("{failed} of {} files could not be imported (see above); the others are in", files.len());
    }
    Ok(())
}
