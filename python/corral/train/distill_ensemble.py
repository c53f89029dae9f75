"""Distil a `corral.train ensemble` model back into one 2x256 network (the experiment of
docs/training-history.md, "Ensembles of students": the HS-DRL shipped before the
ensemble of six, and one of its members).

    python -m corral.train distill-ensemble runs/ens-8303-top32/hs-drl.card.json /tmp/dist/hs-drl.onnx

States: `--labels` decisions where the ensemble acts beside SCA (training starts
random:50000:41), then `--rounds` times half as many where the student acts (DAgger);
targets: the ensemble's masked softmax; `--epochs` of Adam on the aggregate each time.
Prints the agreement with the ensemble; validate the result with `corral.train select`
(or `corral.train.runs.validate`) on a fresh set.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from .._corral import EventVecEnv
from ..export import card_path
from .ensemble import member
from .nets import Ensemble, Net, export, masked_argmax, verify

CONDITIONS = "random:50000:41"


class Distillation:
    """A student `Net(256, 2)` and the ensemble it learns from, on `EventVecEnv` worlds
    beside SCA."""

    def __init__(self, ens: Ensemble, epochs: int):
        self.ens = ens
        self.epochs = epochs
        self.env = EventVecEnv("hs", 16, [CONDITIONS], seed=41, time_limit_s=300.0)
        self.student = Net(256, 2)

    def teacher(self, x: np.ndarray) -> torch.Tensor:
        """The ensemble's logits, in chunks (32 members' activations of 500 K states do not fit)."""
        with torch.no_grad():
            return torch.cat([self.ens(torch.as_tensor(x[i : i + 8192])) for i in range(0, len(x), 8192)])

    def collect(self, n: int, use_student: bool) -> tuple[np.ndarray, np.ndarray]:
        """`n` decision states (and masks), the ensemble or the student acting (masked argmax)."""
        d = self.env.observe()
        xs, ms, k = [], [], 0
        with tqdm(total=n, desc="states", unit="state") as bar:
            while k < n:
                dec = d["deciding"]
                with torch.no_grad():
                    lg = (self.student.actor(torch.as_tensor(d["obs"])) if use_student else self.teacher(d["obs"])).numpy()
                xs.append(d["obs"][dec])
                ms.append(d["masks"][dec])
                k += int(dec.sum())
                bar.update(int(dec.sum()))
                d = self.env.step(masked_argmax(lg, d["masks"]))
        return np.concatenate(xs), np.concatenate(ms)

    def fit(self, x: np.ndarray, m: np.ndarray) -> float:
        """`epochs` of Adam on the ensemble's masked softmax; returns the argmax agreement."""
        opt = torch.optim.Adam(self.student.actor.parameters(), lr=1e-3)
        X, M = torch.as_tensor(x), torch.as_tensor(m)
        Q = torch.softmax(Net.masked(self.teacher(x), M), 1)
        g = torch.Generator().manual_seed(0)
        for _ in tqdm(range(self.epochs), desc="fit", unit="epoch"):
            perm = torch.randperm(len(X), generator=g)
            for i in range(0, len(X), 512):
                idx = perm[i : i + 512]
                loss = -(Q[idx] * torch.log_softmax(Net.masked(self.student.actor(X[idx]), M[idx]), 1)).sum(1).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
        with torch.no_grad():
            return float((Net.masked(self.student.actor(X), M).argmax(1) == Q.argmax(1)).float().mean())


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m corral.train distill-ensemble", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("card", type=Path, help="the ensemble's card (its members are read from it)")
    ap.add_argument("out", type=Path)
    ap.add_argument("--labels", type=int, default=60_000)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    card = json.loads(args.card.read_text())
    ens = Ensemble([member(Path(m["file"]))[0] for m in card["training"]["members"]]).eval()
    dist = Distillation(ens, args.epochs)

    t0 = time.time()
    X, Mk = dist.collect(args.labels, False)
    rounds = [{"round": 0, "acting": "ensemble", "states": len(X), "agreement": round(dist.fit(X, Mk), 4)}]
    print(f"agreement {rounds[-1]['agreement']:.4f} on {len(X)} states, {time.time() - t0:.0f} s")
    for r in range(args.rounds):
        x2, m2 = dist.collect(args.labels // 2, True)
        X, Mk = np.concatenate([X, x2]), np.concatenate([Mk, m2])
        rounds.append({"round": r + 1, "acting": "student", "states": len(X), "agreement": round(dist.fit(X, Mk), 4)})
        print(f"round {r + 1}: agreement {rounds[-1]['agreement']:.4f} on {len(X)} states, {time.time() - t0:.0f} s")
    training = {
        "algorithm": "distilled from an ensemble of dagger candidates (soft targets: its masked softmax; DAgger rounds)",
        "mode": card["training"].get("mode") or {"sp": "self-play: one policy drives both herders", "hs": "beside the SCA heuristic AA"}[card["mode"]],
        "policy": "MLP 2x256 tanh (actor only)",
        "tool": "python -m corral.train distill-ensemble",
        "ensemble": {"card": str(args.card), "sha256": card["sha256"], "members": card["training"]["members"]},
        "conditions": [CONDITIONS],
        "worlds": 16,
        "epochs_per_round": args.epochs,
        "optimizer": "Adam, lr 1e-3, minibatch 512",
        "rounds": rounds,
        "wall_time_s": round(time.time() - t0, 1),
    }
    out = export(dist.student, args.out, card["name"], card["mode"], training)
    rng = np.random.default_rng(0)
    probe = np.concatenate([X[:512], rng.normal(0, 0.5, size=(512, X.shape[1])).astype(np.float32)])
    pm = np.concatenate([Mk[:512], np.ones((512, Mk.shape[1]), dtype=bool)])
    out["training"]["export_check"] = verify(args.out, dist.student, probe, pm)
    card_path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(args.out, out["sha256"])
    return out


if __name__ == "__main__":
    main()
