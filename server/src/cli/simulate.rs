//! `corral simulate`: headless trials with AAs in every herder slot.

use crate::core::policies::Policy;
use crate::core::trials::parse_trial_list;
use crate::files::plot::write_birdseye_svg;
use anyhow::{Context, bail};
use clap::Args;
use corral_sim::headless::{Slot, TrialSummary, humanlike_slot, run_trial, world_of_slots};
use corral_sim::humanlike::{HumanLikeParams, Rule};
use corral_sim::world::HerderKind;
use corral_sim::{ModelParams, Outcome, Profile, TargetSelector, TrialCondition, World};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `corral simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// A condition file in the original format (e.g. iniExperimentC.csv).
    #[arg(long)]
    pub conditions: PathBuf,
    /// Trials to run, by trial_id: `1,4-6`. Default: all.
    #[arg(long)]
    pub trials: Option<String>,
    /// Target-selection policy for every slot, or one per slot: `sca`, `sca,dcz`, a
    /// learned model `onnx:models/hs-drl.onnx` (mixed: `onnx:models/hs-drl.onnx,sca`),
    /// `plan`, or the human-like herder `humanlike` (table 5.1's mix of rules, a reaction
    /// delay, heading noise; `humanlike:sca` for one rule).
    #[arg(long, default_value = "sca")]
    pub policy: String,
    /// Time limit per trial, s. Default: the file's trial_length.
    #[arg(long)]
    pub time_limit: Option<f64>,
    /// Seed of the world's random draws (TA noise).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Brownian noise on TA velocity, m s^-1.5 (off by default, as in the thesis).
    #[arg(long, default_value_t = 0.0)]
    pub ta_noise: f64,
    /// The model's rules: `thesis` (every rule as the thesis states it) or `improved`
    /// (settling release and the project's other improvements; see docs/model.md).
    #[arg(long, default_value = "thesis")]
    pub profile: Profile,
    /// Override a model parameter: `dpmp.stop_margin=0.5`, `selection.release_settling=false`, `selection.collinear_deg=18.9`,
    /// `world.ta_drag=0.25` (repeatable; names as in `corral-sim`'s `Params` types). Overrides win over a
    /// condition file's own DPMP columns.
    #[arg(long = "set", value_name = "GROUP.NAME=VALUE")]
    pub set: Vec<String>,
    /// Where each herder starts: `file` (the row's position and heading) or
    /// `mean-trajectory` (single-herder rows: the first point of the trial's mean human
    /// trajectory, heading along its tangent — the thesis' convention for comparing
    /// simulated and human paths, ch. 4.1.4).
    #[arg(long, default_value = "file", value_parser = ["file", "mean-trajectory"])]
    pub start: String,
    /// Folder of `MEAN_HUMAN_Trial_ID_NN.csv` files for `--start mean-trajectory`
    /// (default: the thesis' iniExperimentA trajectories, embedded).
    #[arg(long)]
    pub mean_trajectories: Option<PathBuf>,
    /// Write a per-tick CSV and a bird's-eye SVG per trial into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Arguments of `corral conditions`: fresh random condition rows.
#[derive(Args, Debug)]
pub struct RandomConditionsArgs {
    /// Rows to draw.
    #[arg(long, default_value_t = 100)]
    pub n: usize,
    /// Seed (the same arguments give the same file).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Herders per row: `1`, `2` or `1-2`.
    #[arg(long, default_value = "1-2")]
    pub herders: String,
    /// Targets per row: `3`, `1-5`, ...
    #[arg(long, default_value = "1-5")]
    pub targets: String,
    /// `trial_length` of every row, s.
    #[arg(long, default_value_t = 300.0)]
    pub trial_length: f64,
    /// Write the file here (default: stdout).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

fn range(flag: &str, s: &str, lo: usize, hi: usize) -> anyhow::Result<(usize, usize)> {
    let parse = |v: &str| v.trim().parse::<usize>().with_context(|| format!("--{flag} `{s}`: expected N or A-B"));
    let (a, b) = match s.split_once('-') {
        Some((a, b)) => (parse(a)?, parse(b)?),
        None => (parse(s)?, parse(s)?),
    };
    if a > b || a < lo || b > hi {
        bail!("--{flag} `{s}`: must lie within {lo}-{hi}");
    }
    Ok((a, b))
}

/// Runs `corral conditions`.
pub fn random_conditions(args: RandomConditionsArgs) -> anyhow::Result<()> {
    if !(1..=100_000).contains(&args.n) {
        bail!("--n must be in 1..=100000");
    }
    if !(args.trial_length > 0.0 && args.trial_length <= 3600.0) {
        bail!("--trial-length must be in (0, 3600] s");
    }
    let spec = corral_sim::conditions::RandomSpec {
        n: args.n,
        seed: args.seed,
        herders: range("herders", &args.herders, 1, 2)?,
        targets: range("targets", &args.targets, 1, 5)?,
        trial_length_s: args.trial_length,
    };
    let text = corral_sim::conditions::to_csv(&corral_sim::conditions::random_rows(&spec));
    match &args.out {
        Some(p) => std::fs::write(p, text).with_context(|| format!("cannot write {}", p.display()))?,
        None => std::io::stdout().lock().write_all(text.as_bytes())?,
    }
    Ok(())
}

/// The closing line of `corral simulate`.
#[derive(Serialize)]
struct Summary {
    summary: bool,
    /// The rule set, and every parameter the run used (overrides included).
    profile: Profile,
    model: ModelParams,
    start: String,
    trials: usize,
    contained: usize,
    median_duration_s: Option<f64>,
    /// Trials in which the progress watchdog handed a guarded selector's decisions to SCA
    /// at least once, and the hand-overs in all (`selection.watchdog_s`).
    trials_with_fallback: usize,
    fallbacks: u64,
    /// Trials in which a hand-over's SCA changed a target the guarded selector had chosen
    /// (the fallback did something), and those changes in all.
    trials_with_fallback_changes: usize,
    fallback_changes: u64,
    sim_seconds: f64,
    wall_seconds: f64,
    realtime_factor: f64,
}

/// A `--policy` entry: anything the server runs, the planning co-herder `plan` (headless
/// runs only for now: its rollouts take milliseconds, longer than a room's tick may wait),
/// or the human-like herder `humanlike[:RULE]` (a stand-in for a participant).
#[derive(Clone)]
pub enum SimPolicy {
    /// A heuristic or an ONNX model.
    Server(Policy),
    /// `plan` (sim::plan) with its settings.
    Plan(corral_sim::plan::PlanParams),
    /// `humanlike` (sim::humanlike): table 5.1's rule mix, or one rule.
    HumanLike(HumanLikeParams),
}

/// Resolves `--policy` once (models are read, checked and timed here, not per trial).
pub fn resolve_policies(spec: &str) -> anyhow::Result<Vec<SimPolicy>> {
    spec.split(',')
        .map(|name| match name.trim() {
            "plan" => Ok(SimPolicy::Plan(corral_sim::plan::PlanParams::default())),
            "humanlike" => Ok(SimPolicy::HumanLike(HumanLikeParams::default())),
            name => match name.strip_prefix("humanlike:") {
                Some(rule) => Ok(SimPolicy::HumanLike(HumanLikeParams::default().with_rule(rule.parse::<Rule>()?))),
                None => Policy::resolve(name).map(SimPolicy::Server).map_err(anyhow::Error::msg),
            },
        })
        .collect()
}

/// One slot per herder slot of `cond` from the resolved `--policy` (one for all, or one
/// per slot), in a run seeded with `seed` (the human-like herder's draws).
pub fn slots(policies: &[SimPolicy], cond: &TrialCondition, model: &ModelParams, seed: u64) -> anyhow::Result<Vec<Slot>> {
    let n = cond.herders.len();
    if policies.len() != 1 && policies.len() != n {
        bail!("--policy lists {} policies but the trial has {n} herder slots; give one for all or one per slot", policies.len());
    }
    (0..n)
        .map(|i| {
            Ok(match &policies[if policies.len() == 1 { 0 } else { i }] {
                SimPolicy::Server(p) => Slot::from(p.selector(&model.selection)),
                SimPolicy::Plan(params) => {
                    Slot::from(Box::new(corral_sim::plan::Planner::new(model.clone(), params.clone())) as Box<dyn TargetSelector>)
                }
                SimPolicy::HumanLike(params) => humanlike_slot(params, cond, i, model, seed).map_err(anyhow::Error::msg)?,
            })
        })
        .collect()
}

/// Median of a list (None when empty).
pub fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 })
}

/// Runs `corral simulate`.
pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.conditions)
        .with_context(|| format!("cannot read condition file {}", args.conditions.display()))?;
    let name = args.conditions.file_name().map_or_else(|| "conditions".into(), |n| n.to_string_lossy().to_string());
    let mut model = args.profile.params();
    if args.ta_noise != 0.0 {
        model.set("world.ta_noise", serde_json::json!(args.ta_noise)).map_err(anyhow::Error::msg)?;
    }
    for s in &args.set {
        let (key, value) = s.split_once('=').with_context(|| format!("--set `{s}`: expected GROUP.NAME=VALUE"))?;
        model.set_str(key.trim(), value).map_err(|e| anyhow::anyhow!("--set `{s}`: {e}"))?;
    }
    let params = model.world.clone();
    let mut set = corral_sim::parse_conditions(&name, &text, &params)?;
    let ids = match &args.trials {
        Some(s) => parse_trial_list(s).map_err(anyhow::Error::msg)?,
        None => set.trials.iter().map(|t| t.trial_id).collect(),
    };
    if let Some(id) = ids.iter().find(|&&id| set.trial(id).is_none()) {
        bail!("{name} has no trial {id}");
    }
    if let Some(t) = args.time_limit
        && !(t > 0.0 && t.is_finite())
    {
        bail!("--time-limit must be a positive number of seconds");
    }
    // With --out, the simulator's line per trial goes beside the tick files too (with the
    // condition file's name), so the analysis reads its outcomes rather than guessing them.
    let mut trials_jsonl = match &args.out {
        Some(dir) => {
            std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
            let path = dir.join("trials.jsonl");
            Some(BufWriter::new(std::fs::File::create(&path).with_context(|| format!("cannot create {}", path.display()))?))
        }
        None => None,
    };
    if args.start == "mean-trajectory" {
        for id in &ids {
            apply_mean_trajectory_start(&mut set, *id, args.mean_trajectories.as_deref())?;
        }
    }
    let conds: Vec<_> = ids.iter().map(|&id| set.trial(id).expect("checked above")).collect();
    // Check the policy list against every trial before running any.
    let policies = resolve_policies(&args.policy)?;
    for c in &conds {
        slots(&policies, c, &model, args.seed)?;
    }

    let bar = ProgressBar::new(conds.len() as u64);
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} trials {elapsed} ({eta} left) {msg}")?);
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut summaries = Vec::new();
    let mut wall = 0.0;
    for cond in conds {
        let time_limit = args.time_limit.unwrap_or(cond.trial_length_s);
        let world = world_of_slots(cond, slots(&policies, cond, &model, args.seed)?, &model, time_limit, args.seed);
        let started = Instant::now();
        let summary = match &args.out {
            None => run_trial(cond.trial_id, world, |_| {}),
            Some(dir) => run_recorded(cond.trial_id, world, dir)?,
        };
        wall += started.elapsed().as_secs_f64();
        if let Some(dir) = &args.out {
            let trail = std::fs::read_to_string(tick_csv_path(dir, cond.trial_id))?;
            write_birdseye_svg(&dir.join(format!("trial_{:03}.svg", cond.trial_id)), cond, &summary, &trail, &params)?;
        }
        serde_json::to_writer(&mut out, &summary)?;
        writeln!(out)?;
        if let Some(w) = trials_jsonl.as_mut() {
            let mut line = serde_json::to_value(&summary)?;
            line["conditions"] = serde_json::json!(name);
            line["profile"] = serde_json::json!(model.profile);
            line["seed"] = serde_json::json!(args.seed);
            line["time_limit_s"] = serde_json::json!(time_limit);
            serde_json::to_writer(&mut *w, &line)?;
            writeln!(w)?;
        }
        bar.set_message(format!("trial {} {:?} {:.1}s", summary.trial_id, summary.outcome, summary.duration_s));
        bar.inc(1);
        summaries.push(summary);
    }
    bar.finish_and_clear();
    if let Some(mut w) = trials_jsonl {
        w.flush().context("writing trials.jsonl")?;
    }
    let sim_seconds: f64 = summaries.iter().map(|s| s.duration_s).sum();
    let contained: Vec<&TrialSummary> = summaries.iter().filter(|s| s.outcome == Outcome::Contained).collect();
    let summary = Summary {
        summary: true,
        profile: model.profile,
        model: model.clone(),
        start: args.start.clone(),
        trials: summaries.len(),
        contained: contained.len(),
        median_duration_s: median(contained.iter().map(|s| s.duration_s).collect()),
        trials_with_fallback: summaries.iter().filter(|s| s.fallbacks.iter().any(|&n| n > 0)).count(),
        fallbacks: summaries.iter().flat_map(|s| &s.fallbacks).map(|&n| u64::from(n)).sum(),
        trials_with_fallback_changes: summaries.iter().filter(|s| s.fallback_changes.iter().any(|&n| n > 0)).count(),
        fallback_changes: summaries.iter().flat_map(|s| &s.fallback_changes).map(|&n| u64::from(n)).sum(),
        sim_seconds,
        wall_seconds: wall,
        realtime_factor: if wall > 0.0 { sim_seconds / wall } else { f64::INFINITY },
    };
    serde_json::to_writer(&mut out, &summary)?;
    writeln!(out)?;
    Ok(())
}

/// Puts the single herder of trial `id` at the start of its mean human trajectory,
/// heading along the tangent there (`--start mean-trajectory`).
fn apply_mean_trajectory_start(set: &mut corral_sim::ConditionSet, id: u32, dir: Option<&Path>) -> anyhow::Result<()> {
    let file = format!("MEAN_HUMAN_Trial_ID_{id:02}.csv");
    let text = match dir {
        Some(d) => {
            let path = d.join(&file);
            std::fs::read_to_string(&path).with_context(|| format!("--start mean-trajectory: cannot read {}", path.display()))?
        }
        None => crate::core::conditions::mean_trajectory(id)
            .with_context(|| {
                format!(
                    "--start mean-trajectory: no mean human trajectory for trial {id} (shipped: iniExperimentA trials {}); give --mean-trajectories DIR",
                    crate::core::conditions::MEAN_TRAJECTORY_TRIALS.map(|t| t.to_string()).join(", ")
                )
            })?
            .to_string(),
    };
    let points = corral_sim::conditions::parse_mean_trajectory(&file, &text)?;
    let (pos, heading) = corral_sim::conditions::trajectory_start(&points, 1.0)
        .with_context(|| format!("{file}: the trajectory never moves 1 m from its start"))?;
    let row = set.trials.iter_mut().find(|t| t.trial_id == id).expect("trial ids are checked");
    if row.herders.len() != 1 {
        bail!(
            "--start mean-trajectory: trial {id} has {} herders; the mean trajectories are single-herder paths",
            row.herders.len()
        );
    }
    row.herders[0].pos = pos;
    row.herders[0].heading = heading;
    Ok(())
}

fn tick_csv_path(dir: &Path, trial_id: u32) -> PathBuf {
    dir.join(format!("trial_{trial_id:03}.csv"))
}

/// The per-tick CSV header: one row per agent per tick.
pub const TICK_CSV_HEADER: &str = "tick,time,agent,kind,x,y,heading,vx,vy,current_target,contained";

/// Runs a trial writing one CSV row per agent per tick.
fn run_recorded(trial_id: u32, world: World, dir: &Path) -> anyhow::Result<TrialSummary> {
    let path = tick_csv_path(dir, trial_id);
    let file = std::fs::File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = BufWriter::new(file);
    writeln!(w, "{TICK_CSV_HEADER}")?;
    let mut err = None;
    let summary = run_trial(trial_id, world, |world| {
        if err.is_none()
            && let Err(e) = write_tick(&mut w, world)
        {
            err = Some(e);
        }
    });
    if let Some(e) = err {
        return Err(e).with_context(|| format!("writing {}", path.display()));
    }
    w.flush()?;
    Ok(summary)
}

fn write_tick(w: &mut impl Write, world: &World) -> std::io::Result<()> {
    let (tick, time) = (world.tick(), world.time());
    for (i, h) in world.herders().iter().enumerate() {
        let kind = match h.kind {
            HerderKind::Human => "human",
            HerderKind::Artificial => "aa",
        };
        let target = world.current_target(i).map_or(String::new(), |t| t.to_string());
        writeln!(
            w,
            "{tick},{time:.2},h{i},{kind},{:.4},{:.4},{:.2},{:.4},{:.4},{target},",
            h.pos.x,
            h.pos.y,
            h.heading.to_degrees(),
            h.vel.x,
            h.vel.y
        )?;
    }
    for (i, t) in world.targets().iter().enumerate() {
        writeln!(
            w,
            "{tick},{time:.2},t{i},target,{:.4},{:.4},,{:.4},{:.4},,{}",
            t.pos.x, t.pos.y, t.vel.x, t.vel.y, t.contained
        )?;
    }
    Ok(())
}
