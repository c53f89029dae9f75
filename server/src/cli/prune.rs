//! `corral prune`: deletes the rooms no study owns ([`crate::db::prune`]), with a progress
//! bar; one JSON line of what was deleted (or would be, with `--dry-run`).

use crate::db::prune::{PruneKind, prune};
use anyhow::Context;
use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// Which rooms `corral prune` deletes.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Kind {
    /// The always-on demo room's logged trials (`corral serve --log-demo`).
    Demo,
    /// Rooms opened through the anonymous room API (demos, bots, load runs).
    Anonymous,
}

/// Arguments of `corral prune`.
#[derive(Args, Debug)]
pub struct PruneArgs {
    /// The SQLite file (a running server may be writing to it).
    #[arg(long, default_value = "./corral.db")]
    pub db: PathBuf,
    /// What to delete. Never a study's room, an admin's, an import, or a room still open.
    #[arg(long, value_enum)]
    pub kind: Kind,
    /// Only rooms created before this time (RFC 3339, e.g. 2026-12-01T00:00:00Z).
    #[arg(long)]
    pub before: Option<String>,
    /// Count what would go; delete nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Then VACUUM, giving the freed space back to the file system (holds the write lock
    /// while it runs: with the server stopped). Without it, later writes reuse the space.
    #[arg(long)]
    pub vacuum: bool,
}

pub async fn run(args: PruneArgs) -> anyhow::Result<()> {
    let before = match &args.before {
        None => None,
        Some(t) => {
            let at = time::OffsetDateTime::parse(t, &time::format_description::well_known::Rfc3339)
                .with_context(|| format!("--before `{t}` is not an RFC 3339 time such as 2026-12-01T00:00:00Z"))?;
            Some(at.to_offset(time::UtcOffset::UTC).format(&time::format_description::well_known::Rfc3339)?)
        }
    };
    if !args.db.is_file() {
        anyhow::bail!("no database at {}", args.db.display());
    }
    let pool = crate::db::store::open(&args.db).await?;
    let kind = match args.kind {
        Kind::Demo => PruneKind::Demo,
        Kind::Anonymous => PruneKind::Anonymous,
    };
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} rooms {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let report = prune(&pool, kind, before.as_deref(), args.dry_run, args.vacuum, |done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })
    .await;
    bar.finish_and_clear();
    pool.close().await;
    println!("{}", serde_json::to_string(&report?)?);
    Ok(())
}
