"""The v2 networks and their model files: what `dagger`, `ensemble` and `distill_ensemble`
share (the layer under them, so that they import it and never each other).

- `Net`: the actor and critic `dagger` trains (tanh MLPs over the 88 `corral-obs-v2`
  features); `build_net` with an `Ensemble` actor.
- `Ensemble`: several actors as one (the mean of their logits), batched per layer.
- `export` / `verify`: an actor as a v2 model with its card (`corral.export`), checked
  torch = onnxruntime = tract; `card_period`: the keep-or-switch period a card names.
- `mlp_from_onnx`, `is_ensemble_model`, `ensemble_from_onnx`: a model file back into torch.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .. import export as onnx_export
from .._corral import DECISION_PERIOD_S, LAYOUT_VERSION_V2, N_ACTIONS, OBS_DIM_V2, OnnxPolicy, layout
from ..export import card_path, masked_argmax

__all__ = ["Ensemble", "Net", "build_net", "card_period", "ensemble_from_onnx", "export", "is_ensemble_model", "masked_argmax",
           "mlp_from_onnx", "verify"]


class Net(nn.Module):
    """Actor and critic, separate MLPs (`layers` x `hidden`, tanh) over the 88 v2
    features. The per-TA slots are sorted (nearest open TA first), so a plain MLP sees
    them in a stable order."""

    def __init__(self, hidden: int = 128, layers: int = 2):
        super().__init__()

        def mlp(out: int) -> nn.Sequential:
            mods: list[nn.Module] = []
            width = OBS_DIM_V2
            for _ in range(layers):
                mods += [nn.Linear(width, hidden), nn.Tanh()]
                width = hidden
            return nn.Sequential(*mods, nn.Linear(width, out))

        self.actor = mlp(N_ACTIONS)
        self.critic = mlp(1)
        with torch.no_grad():
            self.actor[-1].weight.mul_(0.01)

    @staticmethod
    def masked(logits: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        return logits.masked_fill(~masks, -1e9)


def build_net(hidden: int, layers: int, members: list | None = None) -> Net:
    """A `Net`; with `members` ((hidden, layers) each) its actor is an `Ensemble` of that
    many MLPs, trained as one (the mean of their logits is the policy)."""
    net = Net(hidden, layers)
    if members:
        net.actor = Ensemble.shaped([tuple(m) for m in members])
        net.actor.requires_grad_(True)
    return net

def mlp_from_onnx(path: Path) -> nn.Sequential:
    """The actor of a model exported from an `nn.Sequential` of Linear and Tanh layers (a
    shipped model, a distilled one: no run behind it), rebuilt from the file's weights.
    Anything else (another graph, another input width) is refused."""
    import onnx
    from onnx import numpy_helper

    m = onnx.load(str(path))
    init = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    mods: list[nn.Module] = []
    for k, node in enumerate(m.graph.node):
        attrs = {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}
        if node.op_type == "Gemm" and k % 2 == 0 and attrs.get("transB") == 1 and not attrs.get("transA") \
                and attrs.get("alpha", 1.0) == 1.0 and attrs.get("beta", 1.0) == 1.0 and len(node.input) == 3 \
                and node.input[1] in init and node.input[2] in init:
            w, b = init[node.input[1]], init[node.input[2]]
            lin = nn.Linear(w.shape[1], w.shape[0])
            with torch.no_grad():
                lin.weight.copy_(torch.from_numpy(w.copy()))
                lin.bias.copy_(torch.from_numpy(b.copy()))
            mods.append(lin)
        elif node.op_type == "Tanh" and k % 2 == 1:
            mods.append(nn.Tanh())
        else:
            raise SystemExit(f"{path}: not a plain MLP (node {k}: {node.op_type}); name a dagger candidate instead")
    lins = [x for x in mods if isinstance(x, nn.Linear)]
    if not lins or isinstance(mods[-1], nn.Tanh) or lins[0].in_features != OBS_DIM_V2 or lins[-1].out_features != N_ACTIONS:
        raise SystemExit(f"{path}: not a {OBS_DIM_V2} -> {N_ACTIONS} MLP")
    return nn.Sequential(*mods).eval()



def export(net: Net, path: Path, name: str, mode: str, training: dict, evaluation: dict | None = None,
           decision_period_s: float = DECISION_PERIOD_S) -> dict:
    """The actor (`net.actor`) as a v2 model with its card (`corral.export`); the card names the
    "keep or switch" period the model was trained with, which the server then uses."""
    observation = {**layout(LAYOUT_VERSION_V2), "decision_period_s": decision_period_s}
    return onnx_export.export(net.actor, path, name, mode, training, evaluation, obs_dim=OBS_DIM_V2, observation=observation)


def card_period(path: Path) -> float:
    """The "keep or switch" period a v2 model's card names (2 s where it names none)."""
    return onnx_export.decision_period(json.loads(card_path(path).read_text()))


def verify(path: Path, net: Net, obs: np.ndarray, masks: np.ndarray) -> dict:
    """torch = onnxruntime = tract on `obs`: the same masked-argmax action everywhere
    (raises otherwise); returns the largest logit differences."""
    import onnx
    import onnxruntime as ort

    onnx.checker.check_model(str(path))
    with torch.no_grad():
        t = net.actor(torch.as_tensor(obs)).numpy()
    o = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(["logits"], {"obs": obs})[0]
    tract = OnnxPolicy(str(path))
    r = tract.logits(obs)
    acts = [masked_argmax(t, masks), masked_argmax(o, masks), tract.act(obs, masks)]
    for a, label in zip(acts[1:], ("onnxruntime", "tract")):
        bad = np.flatnonzero(a != acts[0])
        if bad.size:
            raise AssertionError(f"{label} disagrees with torch on {bad.size} of {len(obs)} observations")
    return {
        "observations": int(len(obs)),
        "max_abs_logit_diff_onnxruntime": float(np.abs(t - o).max()),
        "max_abs_logit_diff_tract": float(np.abs(t - r).max()),
        "actions_equal": True,
    }



class Ensemble(nn.Module):
    """Observation -> the mean of the members' logits. Members of one shape (tanh MLPs of
    the same depth and width, `Net`'s actor) are stacked and run as one batched
    matrix product per layer, so the graph has a few nodes whatever the number of members."""

    def __init__(self, actors: list[nn.Sequential]):
        super().__init__()
        if not actors:
            raise ValueError("an ensemble needs at least one member")
        groups: dict[tuple, list[nn.Sequential]] = {}
        for a in actors:
            lin = [m for m in a if isinstance(m, nn.Linear)]
            if not all(isinstance(m, (nn.Linear, nn.Tanh)) for m in a) or len(lin) * 2 - 1 != len(a):
                raise ValueError("a member is not a tanh MLP (Linear, Tanh, ..., Linear)")
            groups.setdefault(tuple(m.weight.shape for m in lin), []).append(a)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        self.shape: list[tuple[int, int]] = []  # (members, layers) per group
        for members in groups.values():
            lins = [[m for m in a if isinstance(m, nn.Linear)] for a in members]
            for k in range(len(lins[0])):
                self.weights.append(nn.Parameter(torch.stack([ls[k].weight.detach().T for ls in lins]), requires_grad=False))
                self.biases.append(nn.Parameter(torch.stack([ls[k].bias.detach()[None, :] for ls in lins]), requires_grad=False))
            self.shape.append((len(members), len(lins[0])))

    @classmethod
    def shaped(cls, members: list[tuple[int, int]]) -> "Ensemble":
        """An ensemble of fresh members of these (hidden, layers), to load a state into."""
        return cls([Net(h, k).actor for h, k in members])

    def member_shapes(self) -> list[tuple[int, int]]:
        """(hidden, layers) of every member, in the order `actors` gives them."""
        out = []
        i = 0
        for g, layers in self.shape:
            out += [(int(self.weights[i].shape[2]), layers - 1)] * g
            i += layers
        return out

    def actors(self) -> list[nn.Sequential]:
        """The members as separate tanh MLPs (copies of the current weights), grouped by
        shape as the ensemble holds them: `Ensemble(e.actors())` computes what `e` does."""
        out = []
        i = 0
        for g, layers in self.shape:
            for j in range(g):
                mods: list[nn.Module] = []
                for k in range(layers):
                    w = self.weights[i + k][j].detach().T
                    lin = nn.Linear(w.shape[1], w.shape[0])
                    with torch.no_grad():
                        lin.weight.copy_(w)
                        lin.bias.copy_(self.biases[i + k][j, 0].detach())
                    mods += [lin] if k == layers - 1 else [lin, nn.Tanh()]
                out.append(nn.Sequential(*mods))
            i += layers
        return out

    def member_logits(self, obs: torch.Tensor) -> torch.Tensor:
        """Every member's logits, (members, batch, actions), in the order `actors` gives."""
        outs = []
        i = 0
        for g, layers in self.shape:
            x = obs[None].expand(g, -1, -1)
            for k in range(layers):
                x = torch.matmul(x, self.weights[i + k]) + self.biases[i + k]
                if k < layers - 1:
                    x = torch.tanh(x)
            i += layers
            outs.append(x)
        return torch.cat(outs, 0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.member_logits(obs).mean(0)


def is_ensemble_model(path: Path) -> bool:
    """Whether model `path` is an ensemble as `corral.train ensemble` exports it (a fine-tune
    of one by `dagger --init` too): its layers are matrix products with stacked (3-D) weights."""
    import onnx

    g = onnx.load(str(path)).graph
    stacked = {i.name for i in g.initializer if len(i.dims) == 3}
    return any(n.op_type == "MatMul" and any(x in stacked for x in n.input) for n in g.node)


def ensemble_from_onnx(path: Path) -> Ensemble:
    """An ensemble model (`corral.train ensemble`'s export, or a `dagger --init` fine-tune of
    one; its card beside it) rebuilt from its own file: the stacked weight and bias of every layer
    of every group of members, in graph order. The rebuilt module is checked against
    onnxruntime on random observations; anything else is refused."""
    import onnx
    import onnxruntime as ort
    from onnx import numpy_helper

    m = onnx.load(str(path))
    init = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    weights, biases = [], []
    for node in m.graph.node:
        stacked = [init[x] for x in node.input if x in init and init[x].ndim == 3]
        if node.op_type == "MatMul" and len(stacked) == 1:
            weights.append(stacked[0])
        elif node.op_type == "Add" and len(stacked) == 1:
            biases.append(stacked[0])
    if not weights or len(weights) != len(biases):
        raise SystemExit(f"{path}: not a corral.train.ensemble model (no stacked layers found)")
    # Groups: a layer whose input width is the observation's starts one.
    members: list[tuple[int, int]] = []
    k = 0
    while k < len(weights):
        if weights[k].shape[1] != OBS_DIM_V2:
            raise SystemExit(f"{path}: not a corral.train.ensemble model (a group starts {weights[k].shape[1]} wide)")
        j = k
        while j < len(weights) and not (weights[j].shape[2] == N_ACTIONS and (j + 1 == len(weights) or weights[j + 1].shape[1] == OBS_DIM_V2)):
            j += 1
        if j == len(weights):
            raise SystemExit(f"{path}: not a corral.train.ensemble model (a group without its output layer)")
        members += [(int(weights[k].shape[2]) if j > k else N_ACTIONS, j - k)] * weights[k].shape[0]
        k = j + 1
    ens = Ensemble.shaped(members)
    with torch.no_grad():
        for p, a in zip(ens.weights, weights):
            p.copy_(torch.from_numpy(a.copy()))
        for p, a in zip(ens.biases, biases):
            p.copy_(torch.from_numpy(a.copy()))
    ens.eval()
    probe = np.random.default_rng(0).normal(0, 0.7, size=(64, OBS_DIM_V2)).astype(np.float32)
    ref = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(["logits"], {"obs": probe})[0]
    with torch.no_grad():
        got = ens(torch.from_numpy(probe)).numpy()
    if not np.allclose(got, ref, atol=1e-4):
        raise SystemExit(f"{path}: rebuilt ensemble differs from the file (max logit difference {np.abs(got - ref).max():.2g})")
    return ens
