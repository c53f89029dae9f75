//! `corral export`: the log as files ([`crate::files::export`]), one JSON line of what
//! was written.

use crate::files::export::{ExportOptions, Format, Layout, export_with};
use anyhow::bail;
use clap::Args;
use std::path::PathBuf;

/// Arguments of `corral export`.
#[derive(Args, Debug)]
pub struct ExportArgs {
    /// The SQLite file.
    #[arg(long, default_value = "./corral.db")]
    pub db: PathBuf,
    /// Only this study's rooms and participants.
    #[arg(long)]
    pub study: Option<i64>,
    /// Only these rooms (repeatable); default: every room but the demo room.
    #[arg(long = "room")]
    pub rooms: Vec<i64>,
    /// Only trials started at or after this time (RFC 3339, UTC, e.g. 2026-12-01T00:00:00Z).
    #[arg(long)]
    pub since: Option<String>,
    /// Only trials started before this time (RFC 3339).
    #[arg(long)]
    pub until: Option<String>,
    /// Also the always-on demo room (left out by default: it is not study data).
    #[arg(long)]
    pub include_demo: bool,
    /// Unity layout: also trials that did not finish (running, interrupted); their files
    /// are named `…_{outcome}.csv`.
    #[arg(long)]
    pub include_unfinished: bool,
    /// Layout of the tick data.
    #[arg(long, value_enum, default_value = "tidy")]
    pub format: Format,
    /// Folder layout of `--format unity`.
    #[arg(long, value_enum, default_value = "flat")]
    pub layout: Layout,
    /// Folder to write into (created).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `corral export`.
pub async fn run(args: ExportArgs) -> anyhow::Result<()> {
    if !args.db.is_file() {
        bail!("no database at {}", args.db.display());
    }
    let pool = crate::db::store::open(&args.db).await?;
    let started = std::time::Instant::now();
    let o = ExportOptions {
        rooms: args.rooms,
        study: args.study,
        since: args.since,
        until: args.until,
        include_demo: args.include_demo,
        include_unfinished: args.include_unfinished,
        format: Some(args.format),
        layout: args.layout,
    };
    let report = export_with(&pool, &o, &args.out).await?;
    let mut v = serde_json::to_value(&report)?;
    v["seconds"] = serde_json::json!(started.elapsed().as_secs_f64());
    v["out"] = serde_json::json!(args.out.display().to_string());
    println!("{v}");
    Ok(())
}
