"""Choose one model among several `dagger` runs, on starts none of them saw.

    python -m corral.train select --mode hs --validation random:240:7001 runs/a runs/b models/hs-drl.onnx

Each run chose its own checkpoint on its own 48 validation starts (`dagger`'s rule: the
lowest mean completion time). Comparing runs by those figures compares noisy numbers
measured on different (or few) starts. This plays every candidate of every run given
(`DIR/candidates/*.onnx`, or a `.onnx` file itself) on one fresh, larger set of starts,
as the server plays it (tract), beside SCA in each slot (hs) or beside itself (sp), and
ranks them by the same rule: the lowest mean completion time (timeouts count as the time
limit), the median reported beside it. The evaluation file (iniExperimentC) is never the
selection set: `--validation` must be `random:N:SEED`.

Writes a CSV of every candidate (`--out`) and prints the ranking. `--ship DIR` copies the
chosen model to `DIR/NAME.onnx` with a card: its run's training record, the cross-run
selection (set, rule, the leading candidates) and a check that onnxruntime and tract
take the same actions on it.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..export import card_path
from .runs import validate

CRITERION = "every trial contained, then the lowest mean completion time (timeouts count as the limit), then the lowest median"


def candidates(paths: list[Path]) -> list[Path]:
    """The `.onnx` files behind `paths` (a run directory's `candidates/`, or a file)."""
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted((p / "candidates").glob("*.onnx"))
            if not found:
                raise SystemExit(f"{p}: no candidates/*.onnx (not a dagger run?)")
            out += found
        elif p.suffix == ".onnx" and p.exists():
            out.append(p)
        else:
            raise SystemExit(f"{p}: neither a run directory nor an .onnx file")
    return out


def rank(rows: list[dict]) -> list[dict]:
    """The rule (`CRITERION`): a candidate that contains every trial first, then the lowest
    mean, then the lowest median. Among candidates that each miss some trial, the share
    missed is no key of its own: the mean already counts each timeout as the limit, and on
    thousands of starts a one-trial difference in the share would outvote seconds of mean."""
    return sorted(rows, key=lambda r: (r["success_rate"] < 1.0, r["mean_completion_s"], r["median_completion_s"]))


def run_card(model: Path) -> dict:
    """The card with the training record of the run `model` belongs to (a candidate's own
    card names only its label), or `model`'s card itself."""
    own = json.loads(card_path(model).read_text())
    run = model.parent.parent / f"{own['name']}.card.json" if model.parent.name == "candidates" else None
    card = json.loads(run.read_text()) if run is not None and run.exists() else own
    card["training"] = {**card.get("training", {}), **({"candidate": own["training"]["candidate"]} if "candidate" in own.get("training", {}) else {})}
    return card


def actions_check(path: Path, n: int = 512, seed: int = 0) -> dict:
    """onnxruntime and tract take the same masked-argmax actions on random observations."""
    import onnxruntime as ort

    from .._corral import N_ACTIONS, OBS_DIM_V2, OnnxPolicy

    rng = np.random.default_rng(seed)
    obs = rng.normal(scale=0.5, size=(n, OBS_DIM_V2)).astype(np.float32)
    masks = rng.random((n, N_ACTIONS)) < 0.6
    masks[:, 1] = True
    o = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(["logits"], {"obs": obs})[0]
    t = OnnxPolicy(str(path))
    a_ort = np.where(masks, o, -np.inf).argmax(1)
    a_tract = t.act(obs, masks)
    if not np.array_equal(a_ort, a_tract):
        raise AssertionError(f"{path}: tract and onnxruntime disagree on {int((a_ort != a_tract).sum())} of {n} observations")
    return {"observations": n, "max_abs_logit_diff_tract": float(np.abs(o - t.logits(obs)).max()), "actions_equal": True}


def ship(rows: list[dict], to: Path, validation: str, mode: str) -> dict:
    """Copies the chosen model (`rows[0]`) to `to/NAME.onnx` with its card."""
    src = Path(rows[0]["model"])
    card = run_card(src)
    name = card["name"]
    dst = to / f"{name}.onnx"
    to.mkdir(parents=True, exist_ok=True)
    if src.resolve() != dst.resolve():
        shutil.copyfile(src, dst)
    card["sha256"] = hashlib.sha256(dst.read_bytes()).hexdigest()
    sel = card["training"].setdefault("selection", {})
    if "candidate" in card["training"]:
        # The run chose on its own starts; this one was chosen across runs.
        sel["run_chosen"], sel["chosen"] = sel.get("chosen"), card["training"]["candidate"]
    sel["across_runs"] = {
        "tool": "python -m corral.train select",
        "validation": validation,
        "mode": mode,
        "criterion": CRITERION,
        "candidates": len(rows),
        "chosen": str(src),
        "leading": rows[:10],
    }
    card["evaluation"] = {}  # the evaluation file's figures: `python -m corral.evaluate DST --write-card`
    card["training"].pop("export_check", None)
    card_path(dst).write_text(json.dumps(card, indent=2) + "\n")
    card["training"]["export_check"] = actions_check(dst)  # tract reads the card beside the model
    card_path(dst).write_text(json.dumps(card, indent=2) + "\n")
    return card


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(prog="python -m corral.train select", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("paths", nargs="+", type=Path, help="run directories and/or .onnx files")
    ap.add_argument("--mode", choices=["hs", "sp"], required=True, help="hs: beside SCA in each slot; sp: beside itself")
    ap.add_argument("--validation", required=True, help="random:N:SEED, starts no run trained or chose on")
    ap.add_argument("--time-limit", type=float, default=300.0)
    ap.add_argument("--out", type=Path, default=None, help="CSV of every candidate")
    ap.add_argument("--ship", type=Path, default=None, help="copy the chosen model and its card into this directory (e.g. models)")
    args = ap.parse_args(argv)
    parts = args.validation.split(":")
    if len(parts) != 3 or parts[0] != "random" or not all(x.isdigit() for x in parts[1:]):
        raise SystemExit(f"--validation: expected random:N:SEED, got `{args.validation}`")
    rows = []
    for path in tqdm(candidates(args.paths), desc="candidates", unit="model"):
        r = validate(path, args.mode, args.validation, args.time_limit)
        rows.append({"model": str(path), **r})
    rows = rank(rows)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    for r in rows[:15]:
        print(f"{r['mean_completion_s']:7.2f} {r['median_completion_s']:7.2f} {r['success_rate']:6.3f}  {r['model']}")
    print(json.dumps({"validation": args.validation, "mode": args.mode, "candidates": len(rows), "chosen": rows[0]}))
    if args.ship is not None:
        card = ship(rows, args.ship, args.validation, args.mode)
        print(f"shipped {rows[0]['model']} as {args.ship / (card['name'] + '.onnx')} (sha256 {card['sha256'][:12]})")
    return rows


if __name__ == "__main__":
    main()
