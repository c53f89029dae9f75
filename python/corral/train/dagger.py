"""Train a `corral-obs-v2` target-selection policy (issue 16): DAgger distillation of the
planning co-herder `plan`, then PPO fine-tuning with a per-second discount.

    python -m corral.train dagger --mode hs --out runs/v2-hs            # DAgger + PPO
    python -m corral.train dagger --mode sp --out runs/v2-sp
    python -m corral.train dagger --mode hs --out runs/v2-scratch --dagger-rounds 0 --critic-warmup 0   # PPO from scratch
    python -m corral.train dagger --mode hs --out runs/v2-hs --resume   # go on from DIR/state.pt

The environment is `sim::event_env`
(through `corral._corral.EventVecEnv`): a learned herder decides at events only (no
target, an escape, the periodic "keep or switch" check: every 2 s, or `--decision-period`), each step reports the simulated
seconds it covered (`dt_s`), and the reward is in time (-1/60 per simulated second, +0.1
per containment, -0.2 per escape, divided by the number of TAs).

1. DAgger: round 0 rolls in with `plan` itself, later rounds with the learner (masked
   argmax); `plan` labels every state visited (its decision on that very scene); the
   actor is fitted on the aggregate (cross-entropy, masked logits).
2. Critic warm-up: value regression on the learner's own rollouts, actor frozen.
3. PPO (clipped, large batches): per-row transitions from one decision to the row's
   next, advantages by GAE with `gamma ** dt_s` per transition (a discount per second of
   simulated time, not per step).

Every candidate (the DAgger result, each PPO checkpoint) is exported and played, as the
server plays it (tract), on the validation starts only (`random:48:SEED+1000`: neither
training nor evaluation rows); the best mean completion time is shipped. `DIR/state.pt`
holds everything to resume (weights, optimisers, DAgger data, the phase reached,
candidates). Writes `DIR/curve.csv` (validation success and completion vs PPO steps),
`DIR/curve.svg`, `DIR/candidates/*.onnx`, and `DIR/NAME.onnx` with its card, checked
torch = onnxruntime = tract. When its DAgger phase ends a run writes its own labels to
`DIR/dagger-data.npz`; `--dagger-data A B ...` starts a run's aggregate with earlier
runs' labels (same mode, teacher and teacher settings, checked), as DAgger aggregates.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from .._corral import DECISION_PERIOD_S, LAYOUT_VERSION_V2, check_decision_period, N_ACTIONS, OBS_DIM_V2, EventVecEnv
from ..export import card_path
from .curves import validation_curve
from .nets import Net, build_net, card_period, ensemble_from_onnx, export, is_ensemble_model, masked_argmax, mlp_from_onnx, verify
from .runs import best_candidate, chosen_weights, state_period, validate


def model_init(path: Path) -> dict:
    """What a run started from model `path` records of it: the file, its SHA-256 and its
    card's training record (so a chain of fine-tunes keeps its whole lineage)."""
    card = json.loads(card_path(path).read_text())
    return {"model": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "training": card.get("training", {})}


def act(net: Net, obs: np.ndarray, masks: np.ndarray, sample: bool, rng: np.random.Generator):
    with torch.no_grad():
        o = torch.as_tensor(obs)
        m = torch.as_tensor(masks)
        logits = Net.masked(net.actor(o), m)
        value = net.critic(o).squeeze(1).numpy()
        if sample:
            probs = torch.softmax(logits, 1).numpy().astype(np.float64)
            probs /= probs.sum(1, keepdims=True)
            u = rng.random((len(probs), 1))
            a = (probs.cumsum(1) < u).sum(1).clip(0, N_ACTIONS - 1)
        else:
            a = masked_argmax(logits.numpy(), masks)
        logp = torch.log_softmax(logits, 1).numpy()[np.arange(len(a)), a]
    return a.astype(np.int64), logp, value


# ---------------------------------------------------------------- DAgger


def dagger_round(env: EventVecEnv, net: Net, labels: int, beta: float, rng, teacher: str, bar) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list]:
    """Visits `labels` decision states, acting with the teacher with probability `beta`
    (per decision) and with the learner otherwise; the teacher labels every one, with its
    choice and what each action costs by it (s; `EventVecEnv.teacher_labels`)."""
    d = env.observe()
    xs, ms, ys, cs, eps = [], [], [], [], []
    n = 0
    while n < labels:
        dec = d["deciding"]
        target, costs = env.teacher_labels(teacher)
        mine, _, _ = act(net, d["obs"], d["masks"], sample=False, rng=rng)
        xs.append(d["obs"][dec])
        ms.append(d["masks"][dec])
        ys.append(target[dec])
        cs.append(costs[dec])
        use_teacher = rng.random(len(target)) < beta
        a = np.where(use_teacher, target, mine)
        d = env.step(a)
        eps += d["episodes"]
        n += int(dec.sum())
        bar.update(int(dec.sum()))
    return np.concatenate(xs), np.concatenate(ms), np.concatenate(ys), np.concatenate(cs), eps


def soft_targets(costs: np.ndarray, temperature_s: float) -> np.ndarray:
    """The teacher's costs as a distribution over actions: `softmax(-(cost - cheapest) /
    temperature_s)`; forbidden actions (infinite cost) get 0. Actions within a fraction of
    a second of the best share the mass; a choice that costs seconds more gets almost none."""
    regret = costs - costs.min(axis=1, keepdims=True)
    w = np.exp(-np.minimum(regret / temperature_s, 80.0)) * np.isfinite(costs)
    return (w / w.sum(axis=1, keepdims=True)).astype(np.float32)


REGRET_CAP_S = 30.0


def regret_table(costs: np.ndarray) -> np.ndarray:
    """Seconds each action costs over the teacher's best (forbidden actions 0: the mask
    already rules them out), capped at `REGRET_CAP_S` so that a rollout that ends in a
    timeout does not outweigh everything else."""
    regret = costs - costs.min(axis=1, keepdims=True)
    return np.where(np.isfinite(regret), np.minimum(regret, REGRET_CAP_S), 0.0).astype(np.float32)


def fit_actor(net: Net, x, m, y, epochs: int, lr: float, seed: int, costs=None, temperature_s: float = 1.0, expected_regret: bool = False,
              per_member: bool = False) -> float:
    """Fits the actor to the teacher: cross-entropy on its choices (`costs` None), or on
    the soft targets of its costs (cost-sensitive: a near-tie is a small mistake); with
    `expected_regret`, plus the policy's expected regret in units of `temperature_s`
    (`sum_a pi(a) * regret(a) / T`): a decision where the wrong TA costs 10 s weighs ten
    times one where it costs 1 s, and one where every TA costs the same weighs nothing.
    With `per_member` (an ensemble actor) each member is fitted to the labels on its own
    (the mean of the members' losses), as the members of a deep ensemble are trained,
    rather than their averaged logits; the returned accuracy is the ensemble's."""
    g = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(net.actor.parameters(), lr=lr)
    x, m, y = torch.as_tensor(x), torch.as_tensor(m), torch.as_tensor(y)
    q = None if costs is None else torch.as_tensor(soft_targets(costs, temperature_s))
    r = torch.as_tensor(regret_table(costs)) / temperature_s if expected_regret and costs is not None else None
    for _ in range(epochs):
        perm = torch.randperm(len(x), generator=g)
        for i in range(0, len(x), 512):
            idx = perm[i : i + 512]
            if per_member:
                z = net.actor.member_logits(x[idx])  # (members, batch, actions): each member's rows
                k = z.shape[0]
                logits = Net.masked(z.reshape(-1, z.shape[2]), m[idx].repeat(k, 1))
                yy, qq, rr = y[idx].repeat(k), None if q is None else q[idx].repeat(k, 1), None if r is None else r[idx].repeat(k, 1)
            else:
                logits = Net.masked(net.actor(x[idx]), m[idx])
                yy, qq, rr = y[idx], None if q is None else q[idx], None if r is None else r[idx]
            if qq is None:
                loss = nn.functional.cross_entropy(logits, yy)
            else:
                loss = -(qq * torch.log_softmax(logits, 1)).sum(1).mean()
            if rr is not None:
                loss = loss + (torch.softmax(logits, 1) * rr).sum(1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        return float((Net.masked(net.actor(x), m).argmax(1) == y).float().mean())


# ---------------------------------------------------------------- PPO with gamma ** dt


def rollout(env: EventVecEnv, net: Net, decisions: int, rng, state: dict) -> dict:
    """At least `decisions` transitions (one per decision of a row, to that row's next
    decision or the episode's end): obs, mask, action, logp, value, reward, dt, terminal,
    next value, successor index (the same row's next transition, -1 if none)."""
    d = state.get("last") or env.observe()
    buf = {k: [] for k in ("obs", "mask", "act", "logp", "val", "rew", "dt", "term", "next_val", "succ")}
    pend: dict[int, int] = {}
    eps = []
    n = 0

    def close(i, next_val, term):
        buf["next_val"][i] = next_val
        buf["term"][i] = term

    while True:
        dec = d["deciding"]
        a, logp, val = act(net, d["obs"], d["masks"], sample=True, rng=rng)
        for r in np.flatnonzero(dec):
            if r in pend:  # the row's previous transition ends at this decision
                close(pend[r], float(val[r]), False)
                buf["succ"][pend[r]] = len(buf["obs"])
            pend[r] = len(buf["obs"])
            for k, v in (("obs", d["obs"][r]), ("mask", d["masks"][r]), ("act", a[r]), ("logp", logp[r]), ("val", val[r])):
                buf[k].append(v)
            buf["rew"].append(0.0)
            buf["dt"].append(0.0)
            buf["term"].append(False)
            buf["next_val"].append(0.0)
            buf["succ"].append(-1)
            n += 1
        if n >= decisions:
            break
        d = env.step(a)
        for r, i in pend.items():
            buf["rew"][i] += float(d["rewards"][r])
            buf["dt"][i] += float(d["dt_s"][r])
        ended = np.flatnonzero(d["terminated"] | d["truncated"])
        if ended.size:
            with torch.no_grad():
                fv = net.critic(torch.as_tensor(d["final_obs"][ended])).squeeze(1).numpy()
            for r, v in zip(ended, fv):
                if r in pend:
                    close(pend.pop(r), 0.0 if d["terminated"][r] else float(v), bool(d["terminated"][r]))
        eps += d["episodes"]
    # Open transitions at the end: bootstrap from the row's own value estimate of now.
    for r, i in pend.items():
        buf["next_val"][i] = float(buf["val"][i])
    # The rows that decide now act at the start of the next rollout (their transitions
    # there start afresh): keep the env's current state for it.
    state["last"] = d
    out = {k: np.asarray(v) for k, v in buf.items()}
    open_rows = np.array(sorted(pend.values()), dtype=np.int64)
    out["open"] = np.zeros(len(out["obs"]), dtype=bool)
    out["open"][open_rows] = True
    out["episodes"] = eps
    return out


def advantages(b: dict, gamma_s: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    g = gamma_s ** b["dt"]
    delta = b["rew"] + g * b["next_val"] * (~b["term"]) - b["val"]
    adv = np.zeros_like(delta)
    for i in range(len(delta) - 1, -1, -1):
        s = b["succ"][i]
        adv[i] = delta[i] + (g[i] * lam * adv[s] if s >= 0 and not b["term"][i] else 0.0)
    return adv, adv + b["val"]


def ppo_update(net: Net, opt_actor, opt_critic, b: dict, adv, ret, args, actor_on: bool, seed: int) -> dict:
    keep = ~b["open"]
    o = torch.as_tensor(b["obs"][keep], dtype=torch.float32)
    m = torch.as_tensor(b["mask"][keep])
    a = torch.as_tensor(b["act"][keep])
    old = torch.as_tensor(b["logp"][keep], dtype=torch.float32)
    A = torch.as_tensor(adv[keep], dtype=torch.float32)
    A = (A - A.mean()) / (A.std() + 1e-8)
    R = torch.as_tensor(ret[keep], dtype=torch.float32)
    g = torch.Generator().manual_seed(seed)
    stats = {"clip_frac": 0.0, "value_loss": 0.0, "kl": 0.0}
    n = len(o)
    for _ in range(args.ppo_epochs):
        perm = torch.randperm(n, generator=g)
        for i in range(0, n, args.minibatch):
            idx = perm[i : i + args.minibatch]
            vloss = ((net.critic(o[idx]).squeeze(1) - R[idx]) ** 2).mean()
            opt_critic.zero_grad()
            vloss.backward()
            nn.utils.clip_grad_norm_(net.critic.parameters(), 0.5)
            opt_critic.step()
            stats["value_loss"] = float(vloss.detach())
            if actor_on:
                logp = torch.log_softmax(Net.masked(net.actor(o[idx]), m[idx]), 1).gather(1, a[idx, None]).squeeze(1)
                ratio = torch.exp(logp - old[idx])
                loss = -torch.min(ratio * A[idx], ratio.clamp(1 - args.clip, 1 + args.clip) * A[idx]).mean()
                opt_actor.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(net.actor.parameters(), 0.5)
                opt_actor.step()
                stats["clip_frac"] = float(((ratio - 1).abs() > args.clip).float().mean())
                stats["kl"] = float((old[idx] - logp).mean().detach())
    return stats


# ---------------------------------------------------------------- the run


def save_state(out: Path, st: dict) -> None:
    tmp = out / "state.pt.tmp"
    torch.save(st, tmp)
    tmp.replace(out / "state.pt")


#: A run's own DAgger labels (`DIR/dagger-data.npz`), written when its DAgger phase ends.
DATA_FILE = "dagger-data.npz"
DATA_FORMAT = "corral-dagger-data-1"


def save_dagger_data(path: Path, data: tuple, meta: dict) -> Path:
    """Writes DAgger labels (observations, masks, the teacher's choices and what each
    action costs) with what they are labels of (`meta`: layout, mode, teacher and its
    settings; the run's keep-or-switch period for the record), so that later runs can
    aggregate them (`--dagger-data`)."""
    arrays = dict(zip(("obs", "masks", "labels", "costs"), data))
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays, meta=np.array(json.dumps({"format": DATA_FORMAT, "labels": int(len(data[0])), **meta})))
    tmp.replace(path)
    return path


def load_dagger_data(paths: list[Path], expect: dict) -> tuple[tuple, list[dict]]:
    """Earlier runs' DAgger labels (their `dagger-data.npz`, or run directories holding
    one), checked to be labels of the same problem as this run's (`expect`: layout, mode,
    teacher and its settings) and well formed (shapes, a teacher's choice the mask
    allows, a finite cost for every allowed action); refused with a message otherwise. Returns
    the labels concatenated, and one record per file (path, sha256, labels)."""
    parts, sources, seen = [], [], set()
    for given in paths:
        f = given / DATA_FILE if given.is_dir() else given
        if not f.is_file():
            raise SystemExit(f"--dagger-data {given}: no such file" + (f" (no {DATA_FILE} in the directory: its DAgger phase has not ended?)" if given.is_dir() else ""))
        raw = f.read_bytes()  # read once: hashed, then loaded from the same bytes
        digest = hashlib.sha256(raw).hexdigest()
        if digest in seen:
            raise SystemExit(f"--dagger-data {given}: named twice (the same labels would count double)")
        seen.add(digest)
        try:
            with np.load(io.BytesIO(raw), allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            meta = json.loads(str(arrays.pop("meta")))
        except (OSError, ValueError, KeyError) as e:
            raise SystemExit(f"--dagger-data {given}: not a dagger run's {DATA_FILE} ({e})") from None
        if not isinstance(meta, dict) or meta.get("format") != DATA_FORMAT:
            raise SystemExit(f"--dagger-data {given}: not a dagger run's {DATA_FILE} (format {meta.get('format') if isinstance(meta, dict) else meta!r})")
        for k, v in expect.items():
            if meta.get(k) != v:
                raise SystemExit(f"--dagger-data {given}: labels of another problem ({k} {meta.get(k)!r}, this run's {v!r})")
        x, m, y, c = (arrays.get(k) for k in ("obs", "masks", "labels", "costs"))
        if x is None or m is None or y is None or c is None:
            raise SystemExit(f"--dagger-data {given}: obs, masks, labels and costs expected, found {sorted(arrays)}")
        n = len(x)
        if x.shape != (n, OBS_DIM_V2) or x.dtype != np.float32 or m.shape != (n, N_ACTIONS) or m.dtype != bool or y.shape != (n,) or y.dtype.kind not in "iu":
            raise SystemExit(f"--dagger-data {given}: malformed arrays (obs {x.shape} {x.dtype}, masks {m.shape} {m.dtype}, labels {y.shape} {y.dtype}; "
                             f"expected (n, {OBS_DIM_V2}) float32, (n, {N_ACTIONS}) bool, (n,) int)")
        if not np.isfinite(x).all() or ((y < 0) | (y >= N_ACTIONS)).any() or not m[np.arange(n), np.clip(y, 0, N_ACTIONS - 1)].all():
            raise SystemExit(f"--dagger-data {given}: an observation that is not finite, or a label the mask forbids")
        if c.shape != (n, N_ACTIONS) or c.dtype != np.float32 or not np.isfinite(c[m]).all():
            raise SystemExit(f"--dagger-data {given}: malformed costs ({c.shape}; finite wherever the mask allows)")
        parts.append((x, m, y.astype(np.int64), c))
        sources.append({"file": str(f), "sha256": digest, "labels": int(n), "run": meta.get("run")})
    return tuple(np.concatenate(a) for a in zip(*parts)), sources


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m corral.train dagger", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", choices=["sp", "hs"], required=True)
    ap.add_argument("--partner", choices=["sca", "humanlike"], default="sca",
                    help="hs: the partner it trains and is validated beside: the SCA heuristic AA (HS-DRL), or the "
                         "human-like herder (sim::humanlike, a stand-in for a participant)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--name", default=None, help="model name (default: sp-drl / hs-drl)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--envs", type=int, default=16, help="worlds stepped together")
    ap.add_argument("--conditions", nargs="+", default=None, help="training starts (default random:50000:SEED)")
    ap.add_argument("--validation", default=None, help="checkpoint selection starts (default random:48:SEED+1000; never the evaluation file)")
    ap.add_argument("--time-limit", type=float, default=300.0)
    ap.add_argument("--decision-period", type=float, default=None,
                    help="seconds between the learned herder's periodic keep-or-switch checks (0.25 to 30; written into the card, "
                         "which the server follows); default 2, or the --init model's card's or run's")
    ap.add_argument("--teacher", choices=["plan", "sca"], default="plan")
    ap.add_argument("--teacher-plan", default=None,
                    help='the teacher plan\'s settings as JSON (PlanParams), e.g. \'{"samples": 4, "rollout_noise": 0.02}\': each candidate judged over 4 nearby futures')
    ap.add_argument("--dagger-rounds", type=int, default=None,
                    help="0: no distillation (PPO from scratch); default 4, or 0 with --init (then every round is on-policy)")
    ap.add_argument("--dagger-labels", type=int, default=12_000, help="teacher labels per DAgger round")
    ap.add_argument("--dagger-data", type=Path, nargs="+", default=None,
                    help="earlier runs' DAgger labels (their DIR/dagger-data.npz, or DIR) of the same mode and teacher, aggregated with this "
                         "run's from its first round on (DAgger's aggregate across runs); each run writes only its own labels")
    ap.add_argument("--dagger-epochs", type=int, default=15)
    ap.add_argument("--dagger-lr", type=float, default=1e-3, help="Adam's learning rate when the actor is fitted to the teacher")
    ap.add_argument("--dagger-loss", choices=["ce", "soft", "regret"], default="ce",
                    help="ce: cross-entropy on the teacher's choices; soft: on softmax(-regret / --dagger-temperature) of its rollout costs; "
                         "regret: soft plus the policy's expected regret / --dagger-temperature")
    ap.add_argument("--dagger-temperature", type=float, default=1.0, help="seconds of regret per e-fold (--dagger-loss soft, regret)")
    ap.add_argument("--ensemble-fit", choices=["joint", "members"], default="joint",
                    help="an ensemble actor (--init an ensemble model): DAgger fits the mean of the members' logits, the policy that "
                         "plays (joint), or each member to the labels on its own (members; on shared labels the members grow alike)")
    ap.add_argument("--critic-warmup", type=int, default=40_000, help="decisions of value-only training before PPO moves the actor")
    ap.add_argument("--ppo-steps", type=int, default=200_000, help="PPO decisions (after the warm-up)")
    ap.add_argument("--rollout", type=int, default=8192, help="decisions per PPO update (large batches)")
    ap.add_argument("--minibatch", type=int, default=2048)
    ap.add_argument("--ppo-epochs", type=int, default=4)
    ap.add_argument("--lr", type=float, default=3e-5, help="actor learning rate in PPO")
    ap.add_argument("--critic-lr", type=float, default=3e-4)
    ap.add_argument("--clip", type=float, default=0.1)
    ap.add_argument("--gamma", type=float, default=0.99, help="discount per simulated second")
    ap.add_argument("--lam", type=float, default=0.95, help="GAE lambda per decision")
    ap.add_argument("--validate-every", type=int, default=50_000, help="PPO decisions between validated checkpoints")
    ap.add_argument("--hidden", type=int, default=128, help="units per hidden layer (actor and critic alike)")
    ap.add_argument("--layers", type=int, default=2, help="hidden layers (actor and critic alike)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--resume", action="store_true", help="go on from DIR/state.pt")
    ap.add_argument("--init", type=Path, default=None,
                    help="start from another run's state.pt (the candidate its selection chose, actor and critic), or from a "
                         "plain-MLP model with its card (a shipped one: its actor; a fresh critic). No DAgger unless "
                         "--dagger-rounds says (then on-policy rounds from those weights); critic warm-up and PPO in this "
                         "run's mode (e.g. HS fine-tuned from an SP run)")
    args = ap.parse_args(argv)

    if args.mode == "sp" and args.partner != "sca":
        ap.error("--partner is for --mode hs (self-play trains beside itself)")
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    args.conditions = args.conditions or [f"random:50000:{args.seed}"]
    args.validation = args.validation or f"random:48:{args.seed + 1000}"
    name = args.name or f"{args.mode}-drl"
    out: Path = args.out
    (out / "candidates").mkdir(parents=True, exist_ok=True)
    # A resumed run's state, read once (it holds the DAgger data: it can be large).
    saved = torch.load(out / "state.pt", weights_only=False) if args.resume and (out / "state.pt").exists() else None
    # Another run's state named by --init, read once too.
    init_state = torch.load(args.init, weights_only=False) if saved is None and args.init is not None and args.init.suffix != ".onnx" else None
    if saved is not None:
        # The period is the run's: a resumed run keeps it (refused if --decision-period says another).
        saved_period = state_period(saved)
        if args.decision_period is not None and args.decision_period != saved_period:
            raise SystemExit(f"--decision-period {args.decision_period}: this run trains with {saved_period} s; a resumed run keeps it")
        args.decision_period = saved_period
    elif args.decision_period is None:
        # The start's own period (a model's card, a run's state; one from before the setting: 2 s).
        if init_state is not None:
            args.decision_period = state_period(init_state)
        elif args.init is not None and args.init.suffix == ".onnx" and card_path(args.init).exists():
            args.decision_period = card_period(args.init)
        else:
            args.decision_period = DECISION_PERIOD_S
    try:
        check_decision_period(args.decision_period)
    except ValueError as e:
        raise SystemExit(f"--decision-period: {e}") from None
    env = EventVecEnv(args.mode, args.envs, args.conditions, seed=args.seed, time_limit_s=args.time_limit,
                      decision_period_s=args.decision_period, partner=args.partner)
    if args.teacher_plan is not None:
        env.teacher_plan = args.teacher_plan
    members = None  # an ensemble actor's members, (hidden, layers) each
    if saved is not None:
        # The network's size is the run's: a resumed run keeps it whatever --hidden / --layers say.
        args.hidden, args.layers = int(saved.get("hidden", 128)), int(saved.get("layers", 2))
        members = saved.get("members")
    init = None
    if args.init is not None and saved is None:
        if args.init.suffix == ".onnx" and not card_path(args.init).exists():
            raise SystemExit(f"--init {args.init}: a model needs its card beside it ({card_path(args.init).name})")
        if args.init.suffix == ".onnx" and is_ensemble_model(args.init):
            # A corral.train ensemble model: its members fine-tuned together (DAgger rolls in with
            # the ensemble, the policy that plays); the critic is one MLP of the first's size.
            ens = ensemble_from_onnx(args.init)
            members = ens.member_shapes()
            args.hidden, args.layers = members[0]
            fresh = build_net(args.hidden, args.layers, members).state_dict()
            weights = fresh | {f"actor.{k}": v for k, v in ens.state_dict().items()}
            init = {**model_init(args.init), "weights": weights}
        elif args.init.suffix == ".onnx":
            actor = mlp_from_onnx(args.init)
            lins = [m for m in actor if isinstance(m, nn.Linear)]
            args.hidden, args.layers = lins[0].out_features, len(lins) - 1
            if any(m.out_features != args.hidden for m in lins[:-1]):
                raise SystemExit(f"--init {args.init}: hidden layers of different widths")
            fresh = Net(args.hidden, args.layers).state_dict()
            weights = fresh | {f"actor.{k}": v for k, v in actor.state_dict().items()}
            init = {**model_init(args.init), "weights": weights}
        else:
            src = init_state
            label, weights = chosen_weights(src)
            args.hidden, args.layers = int(src.get("hidden", 128)), int(src.get("layers", 2))
            members = src.get("members")
            init = {"state": str(args.init), "candidate": label, "weights": weights}
        args.dagger_rounds = args.dagger_rounds or 0
    elif args.dagger_rounds is None:
        args.dagger_rounds = 4
    net = build_net(args.hidden, args.layers, members)
    if init is not None:
        net.load_state_dict(init.pop("weights"))
        print(f"initialised from {init.get('state') or init['model']}" + (f" ({init['candidate']})" if "candidate" in init else ""))
    opt_actor = torch.optim.Adam(net.actor.parameters(), lr=args.lr)
    opt_critic = torch.optim.Adam(net.critic.parameters(), lr=args.critic_lr)
    rng = np.random.default_rng(args.seed)
    st = {"hidden": args.hidden, "layers": args.layers, "members": members, "decision_period_s": args.decision_period, "phase": "dagger", "round": 0, "ppo_steps": 0, "data": None, "candidates": [], "curve": [], "dagger": [], "wall_s": 0.0,
          "init": init}
    if saved is not None:
        st = saved
        net.load_state_dict(st["net"])
        opt_actor.load_state_dict(st["opt_actor"])
        opt_critic.load_state_dict(st["opt_critic"])
        rng = np.random.default_rng(st["rng"])
        env.reset(st["env_seed"])
        print(f"resumed: phase {st['phase']}, round {st['round']}, PPO decisions {st['ppo_steps']}")
        if st.get("teacher_plan"):
            env.teacher_plan = st["teacher_plan"]  # the run's teacher, whatever --teacher-plan says now
    st["teacher_plan"] = env.teacher_plan
    if st.get("members"):  # how an ensemble's members are fitted is the run's, whatever --ensemble-fit says on resume
        args.ensemble_fit = st.setdefault("ensemble_fit", args.ensemble_fit)
    # What this run's labels are labels of: an earlier run's aggregate only if the same.
    problem = {"layout": LAYOUT_VERSION_V2, "mode": args.mode if args.partner == "sca" else f"{args.mode}+{args.partner}",
               "teacher": args.teacher,
               "teacher_plan": json.loads(env.teacher_plan) if args.teacher == "plan" else None}
    if args.dagger_data is not None:
        if "data_from" in st or st["phase"] != "dagger" or st["round"] > 0:
            given = sorted(str(q / DATA_FILE if q.is_dir() else q) for q in args.dagger_data)
            if given != sorted(d["file"] for d in st.get("data_from", [])):
                raise SystemExit("--dagger-data: a resumed run keeps the labels it started with; name the same files, or none")
        elif args.dagger_rounds < 1:
            raise SystemExit("--dagger-data needs --dagger-rounds 1 or more: the labels are aggregated with the run's own rounds")
        else:
            st["data"], st["data_from"] = load_dagger_data(args.dagger_data, problem)
            st["labels_loaded"] = int(len(st["data"][0]))
            print(f"--dagger-data: {st['labels_loaded']} labels from {len(st['data_from'])} file(s)")
    started = time.time() - st["wall_s"]

    def checkpoint():
        st.update(net=net.state_dict(), opt_actor=opt_actor.state_dict(), opt_critic=opt_critic.state_dict(),
                  rng=int(rng.integers(2**63)), env_seed=int(rng.integers(2**63)), wall_s=time.time() - started)
        save_state(out, st)

    def candidate(label: str, steps: int):
        path = out / "candidates" / f"{name}-{label}.onnx"
        export(net, path, name, args.mode, {"candidate": label}, decision_period_s=args.decision_period)
        r = validate(path, args.mode, args.validation, args.time_limit, partner=args.partner)
        row = {"label": label, "ppo_steps": steps, "path": str(path), "state": {k: v.clone() for k, v in net.state_dict().items()}, **r}
        st["candidates"].append(row)
        st["curve"].append({"ppo_steps": steps, "wall_s": round(time.time() - started, 1), **r})
        tqdm.write(f"{label}: validation success {r['success_rate']:.3f}, median {r['median_completion_s']:.1f} s, mean {r['mean_completion_s']:.1f} s")

    # 1. DAgger.
    if st["phase"] == "dagger":
        data = st["data"]
        while st["round"] < args.dagger_rounds:
            k = st["round"]
            # Round 0 rolls in with the teacher, unless the learner starts trained (--init).
            beta = 1.0 if k == 0 and not st.get("init") else 0.0
            with tqdm(total=args.dagger_labels, desc=f"DAgger round {k} (beta {beta})", unit="label", unit_scale=True) as bar:
                x, m, y, c, eps = dagger_round(env, net, args.dagger_labels, beta, rng, args.teacher, bar)
            # (A state saved before the costs were kept holds 3 arrays: its rounds go on with choices only.)
            data = (x, m, y, c) if data is None else tuple(np.concatenate([a, b]) for a, b in zip(data, (x, m, y, c)))
            soft = args.dagger_loss in ("soft", "regret") and len(data) == 4
            acc = fit_actor(net, *data[:3], epochs=args.dagger_epochs, lr=args.dagger_lr, seed=args.seed + k,
                            costs=data[3] if soft else None, temperature_s=args.dagger_temperature,
                            expected_regret=args.dagger_loss == "regret", per_member=bool(st.get("members")) and args.ensemble_fit == "members")
            roll = {"round": k, "beta": beta, "labels": int(len(data[0])), "train_accuracy": round(acc, 4),
                    "episodes": len(eps), "success_rate": round(float(np.mean([e["contained"] for e in eps])), 4) if eps else None,
                    "median_duration_s": round(float(np.median([e["duration_s"] for e in eps])), 2) if eps else None}
            st["dagger"].append(roll)
            tqdm.write(json.dumps(roll))
            st["round"] += 1
            st["data"] = data
            checkpoint()
        if data is not None and len(data) == 4 and len(data[0]) > st.get("labels_loaded", 0):
            # The run's own labels (not those it loaded), for later runs to aggregate.
            k0 = st.get("labels_loaded", 0)
            save_dagger_data(out / DATA_FILE, tuple(d[k0:] for d in data), {**problem, "run": str(out), "seed": args.seed, "conditions": args.conditions,
                                                                                 "decision_period_s": args.decision_period})
        st["phase"] = "warmup"
        st["data"] = None
        env.reset(int(rng.integers(2**63)))
        candidate("dagger" if args.dagger_rounds else "init", 0)
        checkpoint()

    # 2. Critic warm-up, 3. PPO.
    rstate: dict = {}
    total = args.critic_warmup + args.ppo_steps
    done = st.get("warmup_steps", 0) + st["ppo_steps"]
    next_val = (st["ppo_steps"] // args.validate_every + 1) * args.validate_every
    with tqdm(total=total, initial=done, desc="critic warm-up + PPO", unit="decision", unit_scale=True) as bar:
        while st.get("warmup_steps", 0) < args.critic_warmup or st["ppo_steps"] < args.ppo_steps:
            actor_on = st.get("warmup_steps", 0) >= args.critic_warmup
            b = rollout(env, net, args.rollout, rng, rstate)
            adv, ret = advantages(b, args.gamma, args.lam)
            stats = ppo_update(net, opt_actor, opt_critic, b, adv, ret, args, actor_on, seed=args.seed + done)
            n = len(b["obs"])
            done += n
            if actor_on:
                st["ppo_steps"] += n
            else:
                st["warmup_steps"] = st.get("warmup_steps", 0) + n
            eps = b["episodes"]
            bar.update(n)
            if eps:
                bar.set_postfix(success=f"{np.mean([e['contained'] for e in eps]):.2f}", dur=f"{np.median([e['duration_s'] for e in eps]):.0f}s",
                                v=f"{stats['value_loss']:.3f}", clip=f"{stats['clip_frac']:.2f}")
            if actor_on and st["ppo_steps"] >= next_val:
                candidate(f"ppo{st['ppo_steps']}", st["ppo_steps"])
                next_val += args.validate_every
                checkpoint()
    if not st["candidates"] or st["candidates"][-1]["ppo_steps"] != st["ppo_steps"]:
        candidate(f"ppo{st['ppo_steps']}", st["ppo_steps"])
    st["phase"] = "done"
    checkpoint()
    wall = time.time() - started

    # Selection on the validation starts only.
    best = best_candidate(st["candidates"])
    net.load_state_dict(best["state"])
    with (out / "curve.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["ppo_steps", "wall_s", "trials", "success_rate", "median_completion_s", "mean_completion_s"])
        w.writeheader()
        w.writerows(st["curve"])
    validation_curve(out / "curve.csv", out / "curve.svg", f"{name} (v2): validation starts vs PPO decisions")
    training = {
        "algorithm": ("DAgger of `plan` from another model's weights (on-policy rounds), then PPO (clipped, per-second discount)"
                      if st["dagger"] and (init or st.get("init"))
                      else "DAgger distillation of `plan`, then PPO (clipped, per-second discount)" if st["dagger"]
                      else "PPO (clipped, per-second discount) from another run's or model's weights" if init or st.get("init")
                      else "PPO from scratch"),
        **({"init": init or st.get("init")} if init or st.get("init") else {}),
        "trainer": "python/corral/train/dagger.py (own PPO: SB3 has no per-step discount)",
        "policy": (f"ensemble of {len(members)} MLPs (" + ", ".join(sorted({f"{k}x{h}" for h, k in members})) + " tanh), logits averaged, "
                   f"fitted as one; a {args.layers}x{args.hidden} critic; sorted TA slots" if members
                   else f"MLP {args.layers}x{args.hidden} tanh, separate actor and critic; sorted TA slots"),
        "mode": {"sp": "self-play: one policy drives both herders", "hs": "beside the SCA heuristic AA",
                 "hl": "beside the human-like herder (sim::humanlike)"}["hl" if args.partner == "humanlike" else args.mode],
        "environment": f"sim::event_env: decisions at events (no target, escape, {args.decision_period:g} s check), keep by default",
        "decision_period_s": args.decision_period,
        "reward": {"per_second": -1 / 60, "contained": "0.1 / N_TA", "escaped": "-0.2 / N_TA"},
        "seed": args.seed,
        "worlds": args.envs,
        "conditions": args.conditions,
        "time_limit_s": args.time_limit,
        "dagger": {"teacher": args.teacher, **({"teacher_plan": json.loads(env.teacher_plan)} if args.teacher == "plan" else {}), "rounds": st["dagger"], "labels_per_round": args.dagger_labels,
                   **({"data_from": st["data_from"]} if st.get("data_from") else {}), "epochs": args.dagger_epochs, "lr": args.dagger_lr,
                   "loss": args.dagger_loss, **({"ensemble_fit": args.ensemble_fit} if members else {}), **({"temperature_s": args.dagger_temperature} if args.dagger_loss in ("soft", "regret") else {}),
                   **({"regret_cap_s": REGRET_CAP_S} if args.dagger_loss == "regret" else {})},
        "hyperparameters": {k: getattr(args, k) for k in ("critic_warmup", "ppo_steps", "rollout", "minibatch", "ppo_epochs", "lr", "critic_lr", "clip", "gamma", "lam")},
        "ppo_decisions": st["ppo_steps"],
        "wall_time_s": round(wall, 1),
        "machine": f"{platform.machine()}, {torch.get_num_threads()} torch thread(s), torch {torch.__version__}",
        "curve": st["curve"],
        "selection": {
            "validation": args.validation,
            "criterion": "lowest mean completion time on the validation starts (timeouts count as the limit)",
            "candidates": [{k: v for k, v in c.items() if k != "state"} for c in st["candidates"]],
            "chosen": best["label"],
        },
    }
    onnx_path = out / f"{name}.onnx"
    card = export(net, onnx_path, name, args.mode, training, decision_period_s=args.decision_period)
    d = env.observe()
    probe = np.concatenate([d["obs"], rng.normal(0, 0.5, size=(256, OBS_DIM_V2)).astype(np.float32)])
    pm = np.concatenate([d["masks"], np.ones((256, N_ACTIONS), dtype=bool)])
    check = verify(onnx_path, net, probe, pm)
    card["training"]["export_check"] = check
    card_path(onnx_path).write_text(json.dumps(card, indent=2) + "\n")
    print(json.dumps({"model": str(onnx_path), "sha256": card["sha256"], "chosen": best["label"], "wall_time_s": training["wall_time_s"], "check": check}))
    return card


if __name__ == "__main__":
    main()
