"""ONNX export of a trained policy, with its card (`x.onnx` + `x.card.json`).

    python -m corral.export runs/hs/checkpoints/hs-drl_2000000_steps.zip --mode hs --out models/hs-drl.onnx

(`python -m corral.train ppo-v1` exports at the end by itself; this re-exports a checkpoint.)

The exported network maps observations `obs` float32 [batch, OBS_DIM] to unnormalised
`logits` [batch, N_ACTIONS]; the mask is applied outside the network (masked argmax),
identically in onnxruntime, in tract (the server) and here.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import torch

from ._corral import CARD_FORMAT, DECISION_PERIOD_S, N_ACTIONS, OBS_DIM, OnnxPolicy, layout

#: The opset every model is exported with (torch's exporter; tract 0.23 and onnxruntime read it).
OPSET = 18


class LogitsNet(torch.nn.Module):
    """The actor of an SB3 (Maskable)PPO MLP policy: observation -> action logits."""

    def __init__(self, policy):
        super().__init__()
        self.features = policy.pi_features_extractor if hasattr(policy, "pi_features_extractor") else policy.features_extractor
        self.body = policy.mlp_extractor.policy_net
        self.head = policy.action_net

    def forward(self, obs):
        return self.head(self.body(self.features(obs)))


def logits_net(policy) -> torch.nn.Module:
    """The network to export: an SB3 policy's actor, or a module that already maps
    observations to logits (`corral.train.rllib.ActorLogits`, the actor of an RLlib module)."""
    return LogitsNet(policy) if hasattr(policy, "action_net") else policy


def card_path(model: Path) -> Path:
    return model.with_name(model.name.removesuffix(".onnx") + ".card.json")


def decision_period(card: dict) -> float:
    """The keep-or-switch period a v2 card names, s ([`DECISION_PERIOD_S`] where it names
    none, as the simulator reads it)."""
    return float(card.get("observation", {}).get("decision_period_s") or DECISION_PERIOD_S)


def export(policy, path: Path, name: str, mode: str, training: dict, evaluation: dict | None = None,
           obs_dim: int = OBS_DIM, observation: dict | None = None) -> dict:
    """Writes `path` (ONNX, opset `OPSET`) and its card; returns the card. `obs_dim` and
    `observation` (the card's layout, default the v1 one) name another layout's input."""
    net = logits_net(policy).to("cpu").eval()
    dummy = torch.zeros((2, obs_dim), dtype=torch.float32)
    path.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        torch.onnx.export(  # torch.export-based exporter (onnxscript)
            net,
            (dummy,),
            str(path),
            input_names=["obs"],
            output_names=["logits"],
            dynamic_shapes=({0: torch.export.Dim("batch")},),
            opset_version=OPSET,
            dynamo=True,
            external_data=False,
            verbose=False,
        )
    card = {
        "format": CARD_FORMAT,
        "name": name,
        "mode": mode,
        "observation": observation or layout(),
        "input": "obs",
        "output": "logits",
        "opset": exported_opset(path),
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "training": training,
        "evaluation": evaluation or {},
    }
    card_path(path).write_text(json.dumps(card, indent=2) + "\n")
    return card


def exported_opset(path: Path) -> int:
    import onnx

    return next(o.version for o in onnx.load(str(path)).opset_import if o.domain in ("", "ai.onnx"))


def main(argv=None) -> dict:
    import argparse

    from sb3_contrib import MaskablePPO

    ap = argparse.ArgumentParser(prog="python -m corral.export", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", type=Path, help="an SB3 MaskablePPO .zip (final.zip or a checkpoint)")
    ap.add_argument("--out", type=Path, required=True, help="the .onnx to write (its card goes beside it)")
    ap.add_argument("--mode", choices=["sp", "hs"], required=True)
    ap.add_argument("--name", default=None)
    ap.add_argument("--card-from", type=Path, default=None, help="copy `training` (and `evaluation`) from this card")
    args = ap.parse_args(argv)
    model = MaskablePPO.load(args.checkpoint, device="cpu")
    old = json.loads(args.card_from.read_text()) if args.card_from else {}
    training = dict(old.get("training", {}), exported_from=str(args.checkpoint))
    card = export(model.policy, args.out, args.name or args.out.name.removesuffix(".onnx"), args.mode, training, old.get("evaluation"))
    rng = np.random.default_rng(0)
    obs = rng.normal(0, 0.5, size=(1024, OBS_DIM)).astype(np.float32)
    diffs = verify(args.out, model.policy, obs, np.ones((1024, N_ACTIONS), dtype=bool))
    print(json.dumps({"model": str(args.out), "sha256": card["sha256"], "opset": card["opset"], "check": diffs}))
    return card


def masked_argmax(logits: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """The rule tract applies in the server: highest allowed logit, ties to the lowest action."""
    return np.where(masks, logits, -np.inf).argmax(axis=1)


def verify(path: Path, policy, obs: np.ndarray, masks: np.ndarray) -> dict:
    """Runs `obs` through torch, onnxruntime and tract (the Rust path); raises if any
    action differs. Returns the largest logit difference per pair."""
    import onnx
    import onnxruntime as ort

    onnx.checker.check_model(str(path))
    net = logits_net(policy).to("cpu").eval()
    with torch.no_grad():
        t = net(torch.as_tensor(obs)).numpy()
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    o = sess.run(["logits"], {"obs": obs})[0]
    tract = OnnxPolicy(str(path))
    r = tract.logits(obs)
    acts = [masked_argmax(x, masks) for x in (t, o)] + [tract.act(obs, masks)]
    for a, label in zip(acts[1:], ("onnxruntime", "tract")):
        bad = np.flatnonzero(a != acts[0])
        if bad.size:
            raise AssertionError(f"{label} disagrees with torch on {bad.size} of {len(obs)} observations")
    assert o.shape == (len(obs), N_ACTIONS)
    return {"torch_vs_onnxruntime": float(np.abs(t - o).max()), "onnxruntime_vs_tract": float(np.abs(o - r).max())}


if __name__ == "__main__":
    main()
