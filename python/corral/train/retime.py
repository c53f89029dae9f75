"""Set how often a `corral-obs-v2` model's periodic "keep or switch" check comes.

    python -m corral.train retime models/hs-drl.onnx --decision-period 1.0 [--out OTHER.onnx]

A v2 model decides at events: when its herder has no target, when a contained TA
escapes, and at a periodic check (2 s unless its card says otherwise,
`observation.decision_period_s`). The server, `corral.evaluate` and the training
environment all read the period from the card, so it is part of the model: this tool
changes it without touching the network. The ONNX file is copied unchanged (its
SHA-256 stays the card's); the card gets the new period, a `training.retimed` record
(the period before, the one now, when, by what) and loses its `evaluation`, which was
measured under the old period: run `python -m corral.evaluate OUT --write-card` next.
`--out` defaults to the model itself (in place).
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import shutil
from pathlib import Path

from .._corral import LAYOUT_VERSION_V2, check_decision_period
from ..export import card_path, decision_period


def retime(model: Path, period_s: float, out: Path | None = None) -> dict:
    """Writes `out` (default `model`) with its card naming `period_s`; returns the card.
    Refused, with nothing written, for a model without a v2 card, a card that does not
    describe the file, or a period the simulator would refuse."""
    out = out or model
    try:
        period_s = check_decision_period(float(period_s))
    except ValueError as e:
        raise SystemExit(f"--decision-period: {e}") from None
    if model.suffix != ".onnx" or out.suffix != ".onnx":
        raise SystemExit(f"{model} -> {out}: model files end in .onnx")
    if not model.is_file() or not card_path(model).is_file():
        raise SystemExit(f"{model}: needs the model file and its card ({card_path(model).name}) beside it")
    card = json.loads(card_path(model).read_text())
    obs = card.get("observation") if isinstance(card, dict) else None
    if not isinstance(obs, dict) or obs.get("version") != LAYOUT_VERSION_V2:
        raise SystemExit(f"{model}: only a {LAYOUT_VERSION_V2} model has a keep-or-switch period (this card's layout: "
                         f"{obs.get('version') if isinstance(obs, dict) else None})")
    if hashlib.sha256(model.read_bytes()).hexdigest() != card.get("sha256"):
        raise SystemExit(f"{model}: its card's sha256 is not the file's (the card describes another model)")
    before = decision_period(card)
    obs["decision_period_s"] = float(period_s)
    card.setdefault("training", {}).setdefault("retimed", []).append({
        "from_s": before,
        "to_s": float(period_s),
        "date": datetime.datetime.now(datetime.timezone.utc).date().isoformat(),
        "tool": "python -m corral.train retime (the network unchanged)",
    })
    card["evaluation"] = {}
    if out != model:
        shutil.copyfile(model, out)
    card_path(out).write_text(json.dumps(card, indent=2) + "\n")
    return card


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m corral.train retime", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", type=Path, help="a corral-obs-v2 .onnx model with its card beside it")
    ap.add_argument("--decision-period", type=float, required=True, help="seconds between periodic checks (0.25 to 30)")
    ap.add_argument("--out", type=Path, default=None, help="write a copy here instead of changing the model in place")
    args = ap.parse_args(argv)
    card = retime(args.model, args.decision_period, args.out)
    out = args.out or args.model
    r = card["training"]["retimed"][-1]
    print(f"{out}: keep-or-switch check every {r['to_s']:g} s (was {r['from_s']:g} s); its evaluation is cleared: "
          f"python -m corral.evaluate {out} --write-card")
    return card


if __name__ == "__main__":
    main()
