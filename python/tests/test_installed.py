"""The analysis works wherever the package is installed (issue 32, part 4).

A copy of the package (`python/corral` with its built `_corral` extension) in a temporary
site folder, and `python -m corral.analysis simerror`, `fit` (one trial, one start, one
iteration), `report` and `python -m corral.analysis.aa_overlap` run from another temporary
folder with only that copy on PYTHONPATH: no `reference-data/` beside the package, the
repo's `python/` not on sys.path. One interpreter runs every command (one start-up, not
seven) under an audit hook that records every file or folder it opens or lists inside the
repository (outside the venv Python itself lives in); the tests fail on any, so a default
that still points into the source tree fails here even where that tree exists."""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from corral.analysis import data, fit, refdata

ROOT = Path(__file__).resolve().parents[2]
REF = ROOT / "reference-data"

# Runs [module, argv] pairs as `python -m module *argv` would, one after the other, each
# with its own stdout/stderr and exit status; writes what it saw as JSON.
_GUARD = r"""
import contextlib, io, json, os, runpy, sys, traceback
root, spec, result = sys.argv[1:4]
root = os.path.realpath(root)
allowed = {os.path.realpath(p) for p in (sys.prefix, sys.base_prefix, sys.exec_prefix)}

def inside(p, d):
    return p == d or p.startswith(d.rstrip(os.sep) + os.sep)

def in_repo(p):
    p = os.path.realpath(p)
    return inside(p, root) and not any(inside(p, a) for a in allowed)

touched = []

def hook(event, args):
    if event in ("open", "os.listdir", "os.scandir", "glob.glob") and args and isinstance(args[0], (str, bytes, os.PathLike)):
        p = os.fsdecode(args[0])
        if in_repo(p):
            touched.append(f"{event} {p}")

sys.addaudithook(hook)
runs = []
for module, argv in json.load(open(spec)):
    out, err, rc = io.StringIO(), io.StringIO(), 0
    sys.argv = [module, *argv]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
        except SystemExit as e:
            if isinstance(e.code, str):
                print(e.code, file=sys.stderr)
            rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except BaseException:
            traceback.print_exc()
            rc = 1
    runs.append({"module": module, "argv": argv, "rc": rc, "stdout": out.getvalue(), "stderr": err.getvalue()})
import corral
from corral.analysis import refdata
modules = sorted({m.__file__ for m in list(sys.modules.values()) if getattr(m, "__file__", None) and in_repo(m.__file__)})
json.dump({"runs": runs, "touched": touched, "modules": modules, "sys_path": [p for p in sys.path if p and in_repo(p)],
           "corral": corral.__file__, "checkout": None if refdata.checkout() is None else str(refdata.checkout())},
          open(result, "w"))
"""


def _write_export(folder: Path, trials: list[tuple[int, np.ndarray, np.ndarray]]) -> None:
    """A tidy export (herder_ticks.csv, target_ticks.csv, trials.csv) of single-herder
    human trials on iniExperimentA rows: (condition trial id, herder path, cow path)."""
    folder.mkdir(parents=True)
    h, t, info = [], [], []
    for n, (cid, path, cow) in enumerate(trials):
        tid = n + 1
        ticks = np.arange(len(path))
        h.append(pd.DataFrame({"trial_id": tid, "tick": ticks, "time_s": ticks * 0.02, "herder": 0,
                               "x": path[:, 0], "y": path[:, 1], "keys": 0}))
        t.append(pd.DataFrame({"trial_id": tid, "tick": ticks, "target": 0, "x": cow[:, 0], "y": cow[:, 1],
                               "contained": "false"}))
        info.append(f"{tid},{tid},studies/x/iniExperimentA.csv,{cid},timeout,thesis\n")
    pd.concat(h).to_csv(folder / "herder_ticks.csv", index=False)
    pd.concat(t).to_csv(folder / "target_ticks.csv", index=False)
    (folder / "trials.csv").write_text("trial_id,room_id,condition_source,condition_trial_id,outcome,profile\n" + "".join(info))


# Its module-scoped fixture is computed once: the module's tests go to one pytest-xdist worker.
pytestmark = pytest.mark.xdist_group("installed")

@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """Every command run from `work/` against the copy in `site/`; the guard's JSON."""
    base = tmp_path_factory.mktemp("installed")
    assert not str(base.resolve()).startswith(str(ROOT) + os.sep), f"{base}: the temporary folder must be outside the repository"
    pkg = ROOT / "python" / "corral"
    assert list(pkg.glob("_corral*.so")), f"{pkg}: no built _corral extension (scripts/test copies target/release/lib_corral.so there)"
    site, work = base / "site", base / "work"
    shutil.copytree(pkg, site / "corral", ignore=shutil.ignore_patterns("__pycache__", "*.tmp"))
    work.mkdir()
    assert not [p for p in base.rglob("*") if p.name in ("reference-data", "models")], "nothing of the source tree beside the copy"

    means = refdata.mean_trajectories()
    # Trial for row 6: its published mean 2 m to the north; for row 7: the mean itself. A cow
    # within 10 m of the end so nothing is trimmed.
    _write_export(work / "export", [(6, means[6] + [0.0, 2.0], np.tile(means[6][-1] + [1.0, 2.0], (1000, 1))),
                                    (7, means[7], np.tile(means[7][-1] + [1.0, 0.0], (1000, 1)))])
    commands = [
        ["corral.analysis", ["simerror"]],
        ["corral.analysis", ["simerror", "--trials", "6", "--means", str(work / "no-such-folder")]],
        ["corral.analysis", ["fit", "--trials", "6", "--starts", "1", "--maxiter", "1", "--json", "fit.json"]],
        ["corral.analysis", ["report", "export", "--out", "report", "--max-figures", "0"]],
        ["corral.analysis.aa_overlap", ["--trials", "9", "--aas", "heuristic", "--out", "overlap"]],
        ["corral.analysis.aa_overlap", ["--trials", "9", "--aas", "heuristic,hs-drl", "--recordings", "none", "--out", "overlap"]],
        ["corral.analysis.aa_overlap", ["--trials", "9", "--aas", "heuristic", "--recordings", "none", "--time-limit", "5",
                                        "--stride", "5", "--no-figure", "--out", "overlap"]],
    ]
    (base / "commands.json").write_text(json.dumps(commands))
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env |= {"PYTHONPATH": str(site), "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg", "MPLCONFIGDIR": str(base / "mpl")}
    p = subprocess.run([sys.executable, "-c", _GUARD, str(ROOT), str(base / "commands.json"), str(base / "result.json")],
                       cwd=work, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    res = json.loads((base / "result.json").read_text())
    res["work"] = work
    res["site"] = site
    return res


def _run(installed, i: int) -> dict:
    """The i-th command's {"module", "argv", "rc", "stdout", "stderr"}."""
    return installed["runs"][i]


def test_the_copy_runs_and_no_file_of_the_repository_is_read(installed):
    assert Path(installed["corral"]).resolve().is_relative_to(installed["site"].resolve())
    assert installed["checkout"] is None
    assert installed["sys_path"] == [], "the repo's python/ is on sys.path"
    assert installed["modules"] == [], "modules imported from the repository"
    assert installed["touched"] == [], "files of the repository read"


def test_simerror_prints_its_table(installed):
    r = _run(installed, 0)
    assert r["rc"] == 0, r["stderr"]
    rows = [line.split() for line in r["stdout"].splitlines() if re.match(r"\s*\d+\s+\d+\.\d{3}\s", line)]
    assert [int(x[0]) for x in rows] == refdata.mean_trajectory_ids() == list(range(6, 18))
    errors = {int(x[0]): float(x[1]) for x in rows}
    assert all(0 < e < 20 for e in errors.values()) and all(x[3] in ("contained", "timeout") for x in rows)
    # The same numbers as in-process from the source tree.
    assert errors[6] == pytest.approx(fit.sim_error(6, refdata.mean_trajectories()[6])["error_m"], abs=5e-4)
    m = re.search(r"mean error (\d+\.\d+) m", r["stdout"])
    assert m and float(m.group(1)) == pytest.approx(np.mean(list(errors.values())), abs=2e-3)


def test_a_means_folder_that_has_none_says_so(installed):
    r = _run(installed, 1)
    assert r["rc"] == 1 and "--means" in r["stderr"] and "no MEAN_HUMAN_Trial_ID_*.csv" in r["stderr"], r["stderr"]


def test_fit_runs_its_three_stages(installed):
    r = _run(installed, 2)
    assert r["rc"] == 0, r["stderr"]
    lines = [json.loads(x) for x in r["stdout"].splitlines()]
    assert [x["stage"] for x in lines[:3]] == [["c1", "c2"], ["k_g", "k_o"], ["c5", "c6"]]
    assert all(list(x["per_trial"]) == ["6"] for x in lines[:3])
    params = lines[3]["params"]
    assert set(params) == set(fit.THESIS) and 0.1 <= params["c1"] <= 0.9 and 25 <= params["k_g"] <= 60
    assert json.loads((installed["work"] / "fit.json").read_text())["params"] == params


def test_report_scores_against_the_shipped_thesis_means(installed):
    r = _run(installed, 3)
    assert r["rc"] == 0, r["stderr"]
    assert json.loads(r["stdout"])["trials"] == 2
    h = pd.read_csv(installed["work"] / "report" / "herders.csv").set_index("condition")
    assert 1.0 < h.loc["iniExperimentA.csv#6", "error_vs_thesis_mean_m"] <= 2.0 + 1e-9
    assert h.loc["iniExperimentA.csv#7", "error_vs_thesis_mean_m"] == pytest.approx(0.0, abs=1e-9)
    s = pd.read_csv(installed["work"] / "report" / "summary.csv")
    assert s["error_vs_thesis_mean_m"].notna().all()


def test_aa_overlap_names_the_options_for_what_is_not_shipped(installed):
    r = _run(installed, 4)
    assert r["rc"] == 2 and "--recordings DIR" in r["stderr"] and "--recordings none" in r["stderr"], r["stderr"]
    r = _run(installed, 5)
    assert r["rc"] == 2 and "hs-drl" in r["stderr"] and "--models DIR" in r["stderr"], r["stderr"]
    r = _run(installed, 6)
    assert r["rc"] == 0, r["stderr"]
    o = pd.read_csv(installed["work"] / "overlap" / "overlap.csv")
    assert set(o.reference) == {"sca"} and set(o.aa) == {"heuristic"} and len(o) == 2


def test_shipped_reference_data_is_the_source_trees():
    """What the extension compiled in is byte for byte `reference-data/`."""
    files = refdata.condition_files()
    assert files and all((REF / "conditions" / n).read_text() == text for n, text in files.items())
    assert refdata.condition_text("A") == refdata.condition_text("iniExperimentA.csv") == files["iniExperimentA.csv"]
    assert refdata.conditions("C").equals(data.load_conditions(REF / "conditions" / "iniExperimentC.csv"))
    with pytest.raises(KeyError, match="not a shipped condition file"):
        refdata.condition_text("trialTAConditions")
    disk = data.load_mean_trajectories(REF / "mean-human-trajectories")
    shipped = refdata.mean_trajectories()
    assert sorted(shipped) == sorted(disk) and all(np.array_equal(shipped[k], disk[k]) for k in disk)
