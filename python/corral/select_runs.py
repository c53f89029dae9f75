"""Choose one model among several `corral.train_v2` runs, on starts none of them saw.

    python -m corral.select_runs --mode hs --validation random:240:7001 runs/a runs/b models/hs-drl.onnx

Each run chose its own checkpoint on its own 48 validation starts (`train_v2`'s rule: the
lowest mean completion time). Comparing runs by those figures compares noisy numbers
measured on different (or few) starts. This plays every candidate of every run given
(`DIR/candidates/*.onnx`, or a `.onnx` file itself) on one fresh, larger set of starts,
as the server plays it (tract), beside SCA in each slot (hs) or beside itself (sp), and
ranks them by the same rule: the lowest mean completion time (timeouts count as the time
limit), the median reported beside it. The evaluation file (iniExperimentC) is never the
selection set: `--validation` must be `random:N:SEED`.

Writes a CSV of every candidate (`--out`) and prints the ranking.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from tqdm import tqdm

from .train_v2 import validate


def candidates(paths: list[Path]) -> list[Path]:
    """The `.onnx` files behind `paths` (a run directory's `candidates/`, or a file)."""
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted((p / "candidates").glob("*.onnx"))
            if not found:
                raise SystemExit(f"{p}: no candidates/*.onnx (not a corral.train_v2 run?)")
            out += found
        elif p.suffix == ".onnx" and p.exists():
            out.append(p)
        else:
            raise SystemExit(f"{p}: neither a run directory nor an .onnx file")
    return out


def rank(rows: list[dict]) -> list[dict]:
    """The rule: every trial contained first, then the lowest mean, then the lowest median."""
    return sorted(rows, key=lambda r: (-r["success_rate"], r["mean_completion_s"], r["median_completion_s"]))


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("paths", nargs="+", type=Path, help="run directories and/or .onnx files")
    ap.add_argument("--mode", choices=["hs", "sp"], required=True, help="hs: beside SCA in each slot; sp: beside itself")
    ap.add_argument("--validation", required=True, help="random:N:SEED, starts no run trained or chose on")
    ap.add_argument("--time-limit", type=float, default=300.0)
    ap.add_argument("--out", type=Path, default=None, help="CSV of every candidate")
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
    return rows


if __name__ == "__main__":
    main()
