"""One model from several `dagger` candidates: their actors side by side, the
logits averaged (a product of experts under the mask, which the server applies outside
the network as for any model).

    python -m corral.train ensemble --mode hs --out runs/ens/hs-drl.onnx \\
        runs/a/candidates/hs-drl-ppo204800.onnx runs/b/candidates/hs-drl-ppo303104.onnx ...
    python -m corral.train ensemble --mode hs --out runs/ens16/hs-drl.onnx --selection runs/selection.csv --top 16

Each member is named by its candidate file; its weights come from its run's `state.pt`
(the candidate of that label); a model outside a run (a shipped or distilled plain MLP,
its card beside it) is rebuilt from the weights in its own file. So the ensemble is
exported from torch like any model and checked torch = onnxruntime = tract. The card
lists every member (file, run, label and the sha256 of its own ONNX) and the training
records of their runs.

`--validation random:N:SEED` also plays the ensemble, each member alone and SCA + SCA on
one fresh set of starts (`runs.validate`: beside SCA in each slot for hs, beside
itself for sp) and writes the figures into the card. The evaluation file is never that
set.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from .._corral import N_ACTIONS, OBS_DIM_V2, check_decision_period, run_trials
from ..export import card_path
from .nets import Ensemble, build_net, card_period, ensemble_from_onnx, export, is_ensemble_model, mlp_from_onnx, verify
from .runs import score, state_period, validate


#: What the server allows a model's decision at load, p99 (`MAX_DECISION_US` in
#: server/src/core/policies.rs): a slower model is refused there.
MAX_DECISION_US = 2000.0


def decision_times(path: Path, n: int = 500, seed: int = 0) -> dict:
    """One observation per call through tract, as a room decides: p50 / p99 in µs (this
    machine, now; the server times the model again when it loads it)."""
    import time

    from .._corral import OnnxPolicy

    m = OnnxPolicy(str(path))
    obs = np.random.default_rng(seed).normal(0, 0.5, size=(n, OBS_DIM_V2)).astype(np.float32)
    for i in range(20):
        m.logits(obs[i : i + 1])
    t = []
    for i in range(n):
        start = time.perf_counter()
        m.logits(obs[i : i + 1])
        t.append((time.perf_counter() - start) * 1e6)
    return {"decisions": n, "p50_us": round(float(np.percentile(t, 50)), 1), "p99_us": round(float(np.percentile(t, 99)), 1),
            "server_limit_p99_us": MAX_DECISION_US}


def digest(path: Path) -> str:
    if not path.is_file():
        raise SystemExit(f"{path}: no such model file")
    return hashlib.sha256(path.read_bytes()).hexdigest()


def member(path: Path) -> tuple[nn.Module, dict]:
    """The actor behind candidate `path` (`RUN/candidates/NAME-LABEL.onnx`) from
    `RUN/state.pt`, or, for a model outside a run (a shipped or distilled MLP, its card
    beside it), from the file itself; and what the card records of it."""
    if path.parent.name != "candidates":
        if not card_path(path).exists():
            raise SystemExit(f"{path}: not a dagger candidate (expected RUN/candidates/NAME-LABEL.onnx) nor a model with its card")
        card = json.loads(card_path(path).read_text())
        if is_ensemble_model(path):
            ens = ensemble_from_onnx(path)
            shapes = ens.member_shapes()
            info = {"file": str(path), "run": None, "label": card.get("name"), "members": len(shapes),
                    "hidden": shapes[0][0], "layers": shapes[0][1], "sha256": digest(path), "algorithm": card["training"]["algorithm"],
                    "decision_period_s": card_period(path)}
            return ens, info
        actor = mlp_from_onnx(path)
        lins = [x for x in actor if isinstance(x, nn.Linear)]
        info = {"file": str(path), "run": None, "label": card.get("name"), "hidden": lins[0].out_features, "layers": len(lins) - 1,
                "sha256": digest(path), "algorithm": card.get("training", {}).get("algorithm"), "decision_period_s": card_period(path)}
        return actor, info
    run = path.parent.parent
    state_file = run / "state.pt"
    if not state_file.exists():
        raise SystemExit(f"{path}: its run has no state.pt ({state_file})")
    st = torch.load(state_file, map_location="cpu", weights_only=False)
    label = path.name.removesuffix(".onnx").rsplit("-", 1)[-1]
    found = [c for c in st.get("candidates") or [] if c["label"] == label]
    if not found:
        raise SystemExit(f"{path}: no candidate `{label}` in {state_file}")
    net = build_net(st.get("hidden", 128), st.get("layers", 2), st.get("members"))
    net.load_state_dict(found[0]["state"])
    net.eval()
    info = {
        "file": str(path),
        "run": str(run),
        "label": label,
        "hidden": st.get("hidden", 128),
        "layers": st.get("layers", 2),
        "sha256": digest(path),
        "decision_period_s": state_period(st),
    }
    if st.get("members"):
        info["members"] = len(st["members"])
    return net.actor, info


def flatten(actors) -> list[nn.Sequential]:
    """Members as single MLPs: an ensemble named as a member joins with each of its own."""
    return [m for a in actors for m in (a.actors() if isinstance(a, Ensemble) else [a])]


def sca_baseline(mode: str, conditions: str, time_limit_s: float) -> dict:
    """SCA + SCA on `conditions`, counted as `validate` counts (hs plays each start twice)."""
    trials = run_trials(["sca", "sca"], conditions=conditions, time_limit_s=time_limit_s, profile="improved")
    return score(trials * (2 if mode == "hs" else 1), time_limit_s)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m corral.train ensemble", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("members", nargs="*", type=Path, help="dagger candidate files (RUN/candidates/NAME-LABEL.onnx) or plain-MLP models with their cards")
    ap.add_argument("--top", type=int, default=None, help="with --selection: the K leading candidates of a `corral.train select` CSV")
    ap.add_argument("--selection", type=Path, default=None, help="a `corral.train select --out` CSV (ranked best first)")
    ap.add_argument("--mode", choices=["hs", "sp"], required=True)
    ap.add_argument("--out", type=Path, required=True, help="the .onnx to write (its card goes beside it)")
    ap.add_argument("--name", default=None, help="model name (default: hs-drl / sp-drl)")
    ap.add_argument("--validation", default=None, help="random:N:SEED: play the ensemble, each member and SCA + SCA there")
    ap.add_argument("--time-limit", type=float, default=300.0)
    ap.add_argument("--decision-period", type=float, default=None,
                    help="the ensemble's keep-or-switch period, s (written into its card); default the members' (they must agree)")
    args = ap.parse_args(argv)
    if args.validation is not None:
        parts = args.validation.split(":")
        if len(parts) != 3 or parts[0] != "random" or not all(x.isdigit() for x in parts[1:]):
            raise SystemExit(f"--validation: expected random:N:SEED, got `{args.validation}`")
    if (args.top is None) != (args.selection is None):
        raise SystemExit("--top and --selection go together")
    if args.selection is not None:
        if args.top < 1:
            raise SystemExit("--top: at least one member")
        with args.selection.open(newline="") as f:
            ranked = [Path(r["model"]) for r in csv.DictReader(f)]
        # A run started with --init exports its starting weights again: one file, one vote.
        seen = {digest(p) for p in args.members}
        picked = []
        for p in ranked:
            if len(picked) == args.top:
                break
            h = digest(p)
            if h not in seen:
                seen.add(h)
                picked.append(p)
        if len(picked) < args.top:
            raise SystemExit(f"{args.selection}: {len(picked)} distinct candidates, fewer than --top {args.top}")
        args.members = [*args.members, *picked]
    if not args.members:
        raise SystemExit("no members: name candidate files or --selection CSV --top K")
    if len({digest(p) for p in args.members}) != len(args.members):
        raise SystemExit("a member is named twice (the same file, or a copy of it)")
    actors, infos = zip(*(member(p) for p in args.members))
    periods = sorted({i["decision_period_s"] for i in infos})
    if args.decision_period is None and len(periods) > 1:
        raise SystemExit(f"the members were trained with different keep-or-switch periods ({', '.join(f'{p:g} s' for p in periods)}): "
                         "name the ensemble's with --decision-period")
    period = args.decision_period if args.decision_period is not None else periods[0]
    try:
        check_decision_period(period)
    except ValueError as e:
        raise SystemExit(f"--decision-period: {e}") from None
    mlps = flatten(actors)
    ens = Ensemble(mlps).eval()
    name = args.name or f"{args.mode}-drl"
    runs = {}
    for i in infos:
        if i["run"] is None:
            continue
        card_file = Path(i["run"]) / f"{name}.card.json"
        if card_file.exists():
            t = json.loads(card_file.read_text()).get("training", {})
            runs[i["run"]] = {k: t[k] for k in ("algorithm", "seed", "dagger", "ppo_steps", "wall_time_s", "teacher", "teacher_plan", "dagger_loss") if k in t}
    training = {
        "algorithm": "ensemble of dagger candidates (mean of logits)",
        "mode": {"sp": "self-play: one policy drives both herders", "hs": "beside the SCA heuristic AA"}[args.mode],
        "policy": f"{len(mlps)} MLPs (" + ", ".join(sorted({f"{k}x{h}" for h, k in ens.member_shapes()})) + " tanh), logits averaged",
        "tool": "python -m corral.train ensemble",
        "members": list(infos),
        **({"from_selection": {"csv": str(args.selection), "top": args.top}} if args.selection is not None else {}),
        "runs": runs,
    }

    holder = SimpleNamespace(actor=ens)  # nets.export and verify take a net with `.actor`
    card = export(holder, args.out, name, args.mode, training, decision_period_s=period)
    rng = np.random.default_rng(0)
    probe = rng.normal(0, 0.5, size=(512, OBS_DIM_V2)).astype(np.float32)
    masks = rng.random((512, N_ACTIONS)) < 0.6
    masks[:, 1] = True
    card["training"]["export_check"] = verify(args.out, holder, probe, masks)
    card["training"]["decision_time"] = times = decision_times(args.out)
    if times["p99_us"] > MAX_DECISION_US / 2:
        print(f"warning: {args.out}: a decision takes {times['p99_us']:.0f} µs (p99) here; the server refuses a model over "
              f"{MAX_DECISION_US:.0f} µs at load, so on a busy machine it may refuse this one (fewer members decide faster)")
    if args.validation is not None:
        rows = {"sca+sca": sca_baseline(args.mode, args.validation, args.time_limit)}
        for p in tqdm([args.out, *args.members], desc="validation", unit="model"):
            rows["ensemble" if p == args.out else str(p)] = validate(p, args.mode, args.validation, args.time_limit)
        card["training"]["validation"] = {"set": args.validation, "rule": "timeouts count as the limit", "results": rows}
        for k, r in rows.items():
            print(f"{r['mean_completion_s']:7.2f} {r['median_completion_s']:7.2f} {r['success_rate']:6.3f}  {k}")
    card_path(args.out).write_text(json.dumps(card, indent=2) + "\n")
    print(json.dumps({"model": str(args.out), "sha256": card["sha256"], "members": len(mlps)}))
    return card


if __name__ == "__main__":
    main()
