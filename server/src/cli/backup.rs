//! `corral backup`: a consistent copy of the database while the server runs
//! ([`crate::db::backup`]), with a progress bar; one JSON line of what was written.

use clap::Args;
use std::path::PathBuf;

/// Arguments of `corral backup`.
#[derive(Args, Debug)]
pub struct BackupArgs {
    /// The SQLite file (a running server may be writing to it).
    #[arg(long, default_value = "./corral.db")]
    pub db: PathBuf,
    /// Where the copy goes (replaced if it exists; written as FILE.partial until checked).
    #[arg(long)]
    pub out: PathBuf,
}

pub async fn run(args: BackupArgs) -> anyhow::Result<()> {
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {bytes}/{total_bytes} {bytes_per_sec} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(format!("-> {}", args.out.display()));
    let b = crate::db::backup::backup(&args.db, &args.out, |done, expected| {
        bar.set_length(expected.max(done));
        bar.set_position(done);
    })
    .await;
    bar.finish_and_clear();
    let b = b?;
    println!("{}", serde_json::json!({ "backup": b.path, "bytes": b.bytes, "seconds": b.seconds, "integrity": "ok" }));
    Ok(())
}

/// A duration as `corral serve --backup-every` takes it: a number and a unit, `s`, `m`, `h`
/// or `d` (`90s`, `30m`, `6h`, `1d`); at least one second, at most 30 days.
pub fn parse_every(s: &str) -> Result<std::time::Duration, String> {
    let s = s.trim();
    let split =
        s.find(|c: char| !(c.is_ascii_digit() || c == '.')).ok_or_else(|| format!("`{s}`: give a unit (s, m, h or d)"))?;
    let (n, unit) = s.split_at(split);
    let n: f64 = n.parse().map_err(|_| format!("`{s}`: expected a number and a unit, e.g. 6h"))?;
    let secs = n * match unit {
        "s" => 1.0,
        "m" => 60.0,
        "h" => 3600.0,
        "d" => 86400.0,
        other => return Err(format!("`{s}`: unknown unit `{other}` (s, m, h or d)")),
    };
    if !(1.0..=30.0 * 86400.0).contains(&secs) {
        return Err(format!("`{s}`: between 1 s and 30 days"));
    }
    Ok(std::time::Duration::from_secs_f64(secs))
}

/// A size for a flag: a number and K, M, G or T (binary: 1G = 2^30 bytes), or bytes.
pub fn parse_bytes(s: &str) -> Result<u64, String> {
    let s = s.trim();
    let split = s.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(s.len());
    let (n, unit) = s.split_at(split);
    let n: f64 = n.parse().map_err(|_| format!("`{s}`: expected a number and K, M, G or T, e.g. 1G"))?;
    let scale = match unit.trim().to_ascii_uppercase().trim_end_matches("IB").trim_end_matches('B') {
        "" => 1u64,
        "K" => 1 << 10,
        "M" => 1 << 20,
        "G" => 1 << 30,
        "T" => 1 << 40,
        other => return Err(format!("`{s}`: unknown unit `{other}` (K, M, G or T)")),
    };
    let bytes = n * scale as f64;
    if !(0.0..=(1u64 << 60) as f64).contains(&bytes) {
        return Err(format!("`{s}`: out of range"));
    }
    Ok(bytes as u64)
}

#[cfg(test)]
mod tests {
    use super::{parse_bytes, parse_every};

    #[test]
    fn sizes_parse_and_bad_ones_are_refused() {
        assert_eq!(parse_bytes("1G"), Ok(1 << 30));
        assert_eq!(parse_bytes("512M"), Ok(512 << 20));
        assert_eq!(parse_bytes("1.5GiB"), Ok(3 << 29));
        assert_eq!(parse_bytes("4096"), Ok(4096));
        assert!(parse_bytes("lots").is_err());
        assert!(parse_bytes("3X").is_err());
    }
    use std::time::Duration;

    #[test]
    fn backup_periods_parse_and_bad_ones_are_refused() {
        assert_eq!(parse_every("6h"), Ok(Duration::from_secs(6 * 3600)));
        assert_eq!(parse_every("90s"), Ok(Duration::from_secs(90)));
        assert_eq!(parse_every("1.5d"), Ok(Duration::from_secs(129_600)));
        for bad in ["6", "h", "6w", "0s", "31d", "-1h", "1e9h", ""] {
            assert!(parse_every(bad).is_err(), "{bad}");
        }
    }
}
