//! `corral simulate` as a user runs it: the real binary on the shipped condition files.

use std::path::PathBuf;
use std::process::Command;

fn corral() -> Command {
    Command::new(env!("CARGO_BIN_EXE_corral"))
}

fn conditions(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../reference-data/conditions").join(name)
}

fn json_lines(out: &[u8]) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(out).lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect()
}

#[test]
fn prints_one_object_per_trial_and_a_summary_and_writes_csv_and_svg() {
    let dir = tempfile::tempdir().unwrap();
    let out = corral()
        .args(["simulate", "--conditions"])
        .arg(conditions("iniExperimentC.csv"))
        .args(["--trials", "1,4-6", "--policy", "sca,dcz", "--time-limit", "300", "--seed", "5", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines = json_lines(&out.stdout);
    assert_eq!(lines.len(), 5);
    let ids: Vec<u64> = lines[..4].iter().map(|l| l["trial_id"].as_u64().unwrap()).collect();
    assert_eq!(ids, vec![1, 4, 5, 6]);
    for l in &lines[..4] {
        assert_eq!(l["n_herders"], 2);
        assert_eq!(l["outcome"], "contained");
        assert_eq!(l["path_length_m"].as_array().unwrap().len(), 2);
        assert_eq!(l["selection_order"].as_array().unwrap().len(), 2);
        assert_eq!(l["policies"], serde_json::json!(["sca", "dcz"]));
        assert!(l["duration_s"].as_f64().unwrap() > 5.0);
    }
    let s = &lines[4];
    assert_eq!(s["summary"], true);
    assert_eq!(s["trials"], 4);
    assert_eq!(s["contained"], 4);
    assert!(s["realtime_factor"].as_f64().unwrap() > 1.0);
    // Heuristics are never handed over by the watchdog.
    assert_eq!((&s["trials_with_fallback"], &s["fallbacks"]), (&serde_json::json!(0), &serde_json::json!(0)));
    assert_eq!((&s["trials_with_fallback_changes"], &s["fallback_changes"]), (&serde_json::json!(0), &serde_json::json!(0)));
    assert!(lines[..4].iter().all(|l| l["fallbacks"] == serde_json::json!([0, 0])));
    let total: f64 = lines[..4].iter().map(|l| l["duration_s"].as_f64().unwrap()).sum();
    assert!((s["sim_seconds"].as_f64().unwrap() - total).abs() < 1e-6);

    // Per-tick CSV: one row per agent per tick, ticks without gaps.
    let csv = std::fs::read_to_string(dir.path().join("trial_004.csv")).unwrap();
    let mut rows = csv.lines();
    assert_eq!(rows.next().unwrap(), "tick,time,agent,kind,x,y,heading,vx,vy,current_target,contained");
    let n_agents = 2 + lines[1]["n_targets"].as_u64().unwrap() as usize;
    let body: Vec<&str> = rows.collect();
    let ticks = (lines[1]["duration_s"].as_f64().unwrap() / 0.02).round() as usize + 1;
    assert_eq!(body.len(), ticks * n_agents);
    assert!(body[0].starts_with("0,0.00,h0,aa,"));
    assert!(body.last().unwrap().starts_with(&format!("{},", ticks - 1)));
    // The simulator's containment: every cow in at the contained trial's last tick, none at its first.
    assert!(body[body.len() - (n_agents - 2)..].iter().all(|r| r.ends_with(",true")), "{:?}", &body[body.len() - 3..]);
    assert!(body[2..n_agents].iter().all(|r| r.ends_with(",false")));
    // And its line per trial, with the condition file's name, beside the tick files.
    let jsonl = std::fs::read_to_string(dir.path().join("trials.jsonl")).unwrap();
    let saved = json_lines(jsonl.as_bytes());
    assert_eq!(saved.len(), 4);
    for (s, l) in saved.iter().zip(&lines[..4]) {
        assert_eq!(
            (&s["trial_id"], &s["outcome"], &s["duration_s"], &s["policies"]),
            (&l["trial_id"], &l["outcome"], &l["duration_s"], &l["policies"])
        );
        assert_eq!(
            (s["conditions"].as_str(), s["seed"].as_u64(), s["time_limit_s"].as_f64()),
            (Some("iniExperimentC.csv"), Some(5), Some(300.0))
        );
    }
    let svg = std::fs::read_to_string(dir.path().join("trial_004.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("polyline") && svg.contains("trial 4"));
}

#[test]
fn same_seed_same_output() {
    let run = || {
        let out = corral()
            .args(["simulate", "--conditions"])
            .arg(conditions("iniExperimentB.csv"))
            .args(["--trials", "2-3", "--ta-noise", "0.2", "--seed", "11"])
            .output()
            .unwrap();
        let mut l = json_lines(&out.stdout);
        l.pop(); // the summary carries wall time
        l
    };
    assert_eq!(run(), run());
}

#[test]
fn bad_arguments_get_clear_errors() {
    let err = |args: &[&str], file: &str| {
        let out = corral().args(["simulate", "--conditions"]).arg(conditions(file)).args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2));
        assert!(out.stdout.is_empty(), "nothing on stdout when the arguments are wrong");
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    assert!(err(&["--policy", "foo"], "iniExperimentA.csv").contains("unknown policy `foo`"));
    assert!(err(&["--policy", "sca,dcz,sa"], "iniExperimentC.csv").contains("3 policies but the trial has 2 herder slots"));
    assert!(err(&["--trials", "99"], "iniExperimentA.csv").contains("has no trial 99"));
    assert!(err(&["--time-limit=-3"], "iniExperimentA.csv").contains("--time-limit"));
    assert!(err(&["--set", "dpmp.nope=1"], "iniExperimentA.csv").contains("unknown parameter `nope`"));
    assert!(err(&[], "missing.csv").contains("cannot read condition file"));

    let dir = tempfile::tempdir().unwrap();
    let broken = dir.path().join("broken.csv");
    std::fs::write(&broken, "trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x,p1_z,p1_ang,t1_x,t1_z\n1,x,60,1,0,1,0,1,2,0,0.5,0.5\n").unwrap();
    let out = corral().args(["simulate", "--conditions"]).arg(&broken).output().unwrap();
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(
        msg.contains("broken.csv:2:11 (column `t1_x`): target 1 starts at (0.50, 0.50), inside the containment zone"),
        "{msg}"
    );
}

fn repo(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

/// `--policy onnx:PATH,sca`: a learned AA beside SCA, named with the model's hash.
#[test]
fn an_onnx_policy_runs_beside_a_heuristic() {
    let model = repo("models/hs-drl.onnx");
    let out = corral()
        .args(["simulate", "--conditions"])
        .arg(conditions("iniExperimentC.csv"))
        .args(["--trials", "1-3", "--time-limit", "300", "--policy"])
        .arg(format!("onnx:{},sca", model.display()))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines = json_lines(&out.stdout);
    assert_eq!(lines.len(), 4);
    for l in &lines[..3] {
        let p = l["policies"].as_array().unwrap();
        assert!(p[0].as_str().unwrap().starts_with("onnx:hs-drl@"), "{l}");
        assert_eq!(p[1], "sca");
        assert_eq!(l["outcome"], "contained", "{l}");
    }
    // A missing model or a wrong one: a clear error, no output.
    let bad = |policy: String| {
        let out = corral()
            .args(["simulate", "--conditions"])
            .arg(conditions("iniExperimentC.csv"))
            .args(["--policy", &policy])
            .output()
            .unwrap();
        assert!(!out.status.success() && out.stdout.is_empty());
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    assert!(bad("onnx:/no/model.onnx".into()).contains("model /no/model.onnx: No such file"));
    let wrong = repo("sim/tests/fixtures/wrong-output.onnx");
    assert!(bad(format!("onnx:{}", wrong.display())).contains("must return float32 logits [batch, 6]"));
    assert!(bad("onnx:".into()).contains("needs a shipped model (hs-drl, sp-drl) or a path"));
}

fn summary_and_trials(args: &[&str]) -> (Vec<serde_json::Value>, serde_json::Value) {
    let out = corral().arg("simulate").args(args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut lines = json_lines(&out.stdout);
    let summary = lines.pop().unwrap();
    (lines, summary)
}

#[test]
fn set_overrides_win_over_a_files_own_dpmp_columns_and_are_recorded() {
    // The HumanAA files carry DPMP columns; --set must not be silently lost to them.
    let file = conditions("iniExperimentC-HumanAA-HumanPlayer1.csv");
    let file = file.to_str().unwrap();
    let (base, s0) = summary_and_trials(&["--conditions", file, "--trials", "7", "--time-limit", "300"]);
    let (low, s1) = summary_and_trials(&["--conditions", file, "--trials", "7", "--time-limit", "300", "--set", "dpmp.k_g=10"]);
    assert_ne!(base[0]["duration_s"], low[0]["duration_s"], "k_g=10 changed nothing");
    assert_eq!(s0["profile"], "thesis");
    assert_eq!(s1["model"]["overrides"], serde_json::json!([["dpmp.k_g", 10.0]]));
    assert_eq!(s1["model"]["dpmp"]["k_g"], 10.0);
    let (_, s2) = summary_and_trials(&["--conditions", file, "--trials", "7", "--profile", "improved"]);
    assert_eq!(s2["profile"], "improved");
    assert_eq!(s2["model"]["selection"]["release_settling"], true);
}

#[test]
fn mean_trajectory_start_moves_the_herder_to_the_humans_start() {
    let file = conditions("iniExperimentA.csv");
    let file = file.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (a, s) = summary_and_trials(&["--conditions", file, "--trials", "6", "--start", "mean-trajectory", "--out", out]);
    assert_eq!(s["start"], "mean-trajectory");
    assert_eq!(a[0]["outcome"], "contained");
    let csv = std::fs::read_to_string(dir.path().join("trial_006.csv")).unwrap();
    let first: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    // Tick 0 of herder h0: the first point of MEAN_HUMAN_Trial_ID_06 (42.60707, -22.93904).
    assert_eq!(&first[..3], &["0", "0.00", "h0"]);
    assert!(
        (first[4].parse::<f64>().unwrap() - 42.6071).abs() < 1e-3 && (first[5].parse::<f64>().unwrap() + 22.9390).abs() < 1e-3
    );
    // Its heading is the tangent's, not the file's 88.9 degrees.
    let heading: f64 = first[6].parse().unwrap();
    assert!((heading - 88.95).abs() > 1.0, "heading {heading}");
    // Trials without a mean trajectory, and two-herder rows, are refused with a reason.
    let out = corral().args(["simulate", "--conditions", file, "--trials", "2", "--start", "mean-trajectory"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no mean human trajectory for trial 2"));
    let c = conditions("iniExperimentC.csv");
    let out = corral()
        .args(["simulate", "--conditions", c.to_str().unwrap(), "--trials", "7", "--start", "mean-trajectory"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("has 2 herders"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn random_conditions_are_written_in_the_original_format_and_run() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.csv");
    let generate = |seed: &str| {
        let out = corral()
            .args(["conditions", "--n", "12", "--seed", seed, "--herders", "1-2", "--targets", "1-5", "--out"])
            .arg(&path)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        std::fs::read_to_string(&path).unwrap()
    };
    let text = generate("4");
    assert_eq!(text, generate("4"), "the same seed gives the same file");
    assert!(text.starts_with("trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x"));
    assert_eq!(text.lines().count(), 13);
    let (trials, s) = summary_and_trials(&["--conditions", path.to_str().unwrap()]);
    assert_eq!(trials.len(), 12);
    assert_eq!(s["contained"], 12, "{s}");
    let bad = corral().args(["conditions", "--herders", "3"]).output().unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--herders `3`: must lie within 1-2"));
}

/// A `simulate --out` folder with both outcomes, left in `target/test-exports/simulate-out/`
/// for the Python check (`python/tests/test_analysis.py`: `report` agrees with the
/// simulator on every trial's outcome and names each condition after its file), which
/// scripts/test runs after these tests.
#[test]
fn writes_a_simulate_out_folder_for_the_analysis() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/test-exports/simulate-out");
    let _ = std::fs::remove_dir_all(&dir);
    let out = corral()
        .args(["simulate", "--conditions"])
        .arg(conditions("iniExperimentC.csv"))
        .args(["--trials", "1-8", "--time-limit", "50", "--seed", "3", "--profile", "improved", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines = json_lines(&out.stdout);
    let outcomes: Vec<&str> = lines[..8].iter().map(|l| l["outcome"].as_str().unwrap()).collect();
    assert!(outcomes.contains(&"contained") && outcomes.contains(&"timeout"), "both outcomes: {outcomes:?}");
    assert_eq!(std::fs::read_to_string(dir.join("trials.jsonl")).unwrap().lines().count(), 8);
}
