//! The original Unity FirstPersonHerding recording layout: header, rows, and parsing.
//! `p*` human players and `hA*` artificial herders: `x, y, z` (y = height) and a rotation
//! quaternion `xq, yq, zq, wq`; `t*` targets: position, rotation, velocity `xv, yv, zv`,
//! `ct` (contained) and `run`; then `cZxpos, cZy, cZz` and `time`. Plane y = Unity z; a
//! yaw `a` is the quaternion `(0, sin a/2, 0, cos a/2)`. `tKrun` is Unity's "a herder is
//! within the 10 m influence distance" flag ([`run_flags`]).

use crate::db::store::{HerderRow, TargetRow};
use crate::{Error, Result};

const PLAYER_HEIGHT: f64 = 1.0;
const TARGET_HEIGHT: f64 = 0.5;
const CZ_HEIGHT: f64 = 0.2;

/// The header for herders of `kinds` (`human` / `artificial`) and `n_targets` targets.
pub fn header(kinds: &[String], n_targets: usize) -> String {
    let mut cols: Vec<String> = Vec::new();
    let pose = |p: &str, cols: &mut Vec<String>| {
        for s in ["x", "y", "z", "xq", "yq", "zq", "wq"] {
            cols.push(format!("{p}{s}"));
        }
    };
    let humans = kinds.iter().filter(|k| *k != "artificial").count();
    for i in 0..humans {
        pose(&format!("p{i}"), &mut cols);
    }
    for i in 0..kinds.len() - humans {
        pose(&format!("hA{i}"), &mut cols);
    }
    for i in 0..n_targets {
        let p = format!("t{i}");
        pose(&p, &mut cols);
        for s in ["xv", "yv", "zv", "ct", "run"] {
            cols.push(format!("{p}{s}"));
        }
    }
    cols.extend(["cZxpos", "cZy", "cZz", "time"].map(String::from));
    cols.join(",")
}

fn tf(b: bool) -> &'static str {
    if b { "True" } else { "False" }
}

/// Unity's `tKrun` for each cow of a row: true while some herder was within `radius` of
/// it in the previous row (Unity set the flag in the update before it logged the row; the
/// reference recordings agree with this rule in every row). False in the first row.
pub fn run_flags(prev: Option<(&[HerderRow], &[TargetRow])>, n_targets: usize, radius: f64) -> Vec<bool> {
    (0..n_targets)
        .map(|j| {
            prev.is_some_and(|(hs, ts)| {
                ts.get(j).is_some_and(|t| hs.iter().any(|h| (h.0 - t.0).powi(2) + (h.1 - t.1).powi(2) < radius * radius))
            })
        })
        .collect()
}

/// One tick as a Unity row (humans first, then AAs, as in [`header`]); `run` from
/// [`run_flags`].
pub fn row(kinds: &[String], hs: &[HerderRow], ts: &[TargetRow], run: &[bool], time: f64) -> String {
    let mut out: Vec<String> = Vec::with_capacity(8 + 7 * hs.len() + 12 * ts.len());
    let order = (0..hs.len())
        .filter(|&i| kinds.get(i).is_none_or(|k| k != "artificial"))
        .chain((0..hs.len()).filter(|&i| kinds.get(i).is_some_and(|k| k == "artificial")));
    for i in order {
        let h = &hs[i];
        let (s, c) = (h.2 / 2.0).sin_cos();
        out.extend([
            h.0.to_string(),
            PLAYER_HEIGHT.to_string(),
            h.1.to_string(),
            "0".into(),
            s.to_string(),
            "0".into(),
            c.to_string(),
        ]);
    }
    for (j, t) in ts.iter().enumerate() {
        out.extend([t.0.to_string(), TARGET_HEIGHT.to_string(), t.1.to_string(), "0".into(), "0".into(), "0".into(), "1".into()]);
        out.extend([
            t.2.to_string(),
            "0".into(),
            t.3.to_string(),
            tf(t.4).into(),
            tf(run.get(j).copied().unwrap_or(false)).into(),
        ]);
    }
    out.extend(["0".into(), CZ_HEIGHT.to_string(), "0".into(), time.to_string()]);
    out.join(",")
}

/// A parsed recording: per row the herders (humans then AAs) and targets, and times.
pub struct Recording {
    /// `human` / `artificial` per herder, in file order.
    pub kinds: Vec<String>,
    /// Per row.
    pub herders: Vec<Vec<HerderRow>>,
    /// Per row.
    pub targets: Vec<Vec<TargetRow>>,
    /// `time` per row, s.
    pub times: Vec<f64>,
}

/// Parses a recording; herder velocities come from position differences over `dt`. A
/// malformed file is [`Error::Invalid`], its message naming the file, and the line and
/// column where there is one.
pub fn parse(name: &str, text: &str, dt: f64) -> Result<Recording> {
    let mut lines = text.lines();
    let header: Vec<&str> =
        lines.next().ok_or_else(|| Error::invalid(format!("{name}: empty file")))?.split(',').map(str::trim).collect();
    let col = |n: &str| header.iter().position(|h| *h == n);
    let mut herder_cols = Vec::new();
    let mut kinds = Vec::new();
    for (prefix, kind) in [("p", "human"), ("hA", "artificial")] {
        for i in 0.. {
            let Some(x) = col(&format!("{prefix}{i}x")) else { break };
            let need = |s: &str| {
                col(&format!("{prefix}{i}{s}")).ok_or_else(|| Error::invalid(format!("{name}: column {prefix}{i}{s} missing")))
            };
            herder_cols.push((x, need("z")?, need("yq")?, need("wq")?));
            kinds.push(kind.to_string());
        }
    }
    let mut target_cols = Vec::new();
    for i in 0.. {
        let Some(x) = col(&format!("t{i}x")) else { break };
        let need = |s: &str| col(&format!("t{i}{s}")).ok_or_else(|| Error::invalid(format!("{name}: column t{i}{s} missing")));
        target_cols.push((x, need("z")?, need("xv")?, need("zv")?, need("ct")?));
    }
    let time_col = col("time").ok_or_else(|| Error::invalid(format!("{name}: column time missing")))?;
    if herder_cols.is_empty() {
        return Err(Error::invalid(format!("{name}: no player (p0x) or artificial herder (hA0x) columns")));
    }
    let mut rec = Recording { kinds, herders: Vec::new(), targets: Vec::new(), times: Vec::new() };
    for (li, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let num = |i: usize| -> Result<f64> {
            let s = f.get(i).map(|s| s.trim()).unwrap_or("");
            s.parse::<f64>().map_err(|e| {
                Error::invalid(format!(
                    "{name}:{}: column {} (`{}`) is not a number: {e}",
                    li + 2,
                    header.get(i).unwrap_or(&"?"),
                    s
                ))
            })
        };
        let flag = |i: usize| -> Result<bool> {
            match f.get(i).map(|s| s.trim()) {
                Some("True") | Some("true") | Some("1") => Ok(true),
                Some("False") | Some("false") | Some("0") => Ok(false),
                other => Err(Error::invalid(format!(
                    "{name}:{}: column {} (`{}`) is not True/False",
                    li + 2,
                    header.get(i).unwrap_or(&"?"),
                    other.unwrap_or("")
                ))),
            }
        };
        let prev = rec.herders.last().cloned();
        let mut hs: Vec<HerderRow> = Vec::new();
        for (k, &(x, z, yq, wq)) in herder_cols.iter().enumerate() {
            let (px, py) = (num(x)?, num(z)?);
            let yaw = corral_sim::geom::wrap(2.0 * num(yq)?.atan2(num(wq)?));
            let (vx, vy) = match &prev {
                Some(p) => ((px - p[k].0) / dt, (py - p[k].1) / dt),
                None => (0.0, 0.0),
            };
            hs.push(HerderRow(px, py, yaw, vx, vy, None, None));
        }
        let mut ts: Vec<TargetRow> = Vec::new();
        for &(x, z, xv, zv, ct) in &target_cols {
            ts.push(TargetRow(num(x)?, num(z)?, num(xv)?, num(zv)?, flag(ct)?));
        }
        rec.herders.push(hs);
        rec.targets.push(ts);
        rec.times.push(num(time_col)?);
    }
    Ok(rec)
}
