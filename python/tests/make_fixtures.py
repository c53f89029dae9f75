"""Writes the ONNX fixtures of `sim/tests/it/learned.rs`: real exports of small networks
that a loader must refuse or survive. Run from the repository root:

    python python/tests/make_fixtures.py
"""

from pathlib import Path

import torch

from corral.export import OPSET, card_path
import corral
import hashlib
import json

OUT = Path("sim/tests/fixtures")


class Wrong(torch.nn.Module):
    def __init__(self, n_in, n_out):
        super().__init__()
        self.lin = torch.nn.Linear(n_in, n_out)

    def forward(self, obs):
        return self.lin(obs)


class NanLogits(torch.nn.Module):
    """log of the herder's own x: NaN logits whenever it stands left of the CZ (x < 0)."""

    def forward(self, obs):
        return torch.log(obs[:, 0:1]).expand(-1, corral.N_ACTIONS)


def write(net, name, n_in):
    path = OUT / f"{name}.onnx"
    torch.onnx.export(net, (torch.ones((2, n_in)),), str(path), input_names=["obs"], output_names=["logits"],
                      dynamic_shapes=({0: torch.export.Dim("batch")},), opset_version=OPSET, dynamo=True, external_data=False)
    card = {"format": corral.CARD_FORMAT, "name": name, "mode": "test", "observation": corral.layout(), "input": "obs",
            "output": "logits", "opset": OPSET, "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            "training": {"note": "test fixture, untrained"}, "evaluation": {}}
    card_path(path).write_text(json.dumps(card, indent=2) + "\n")


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    write(Wrong(corral.OBS_DIM - 1, corral.N_ACTIONS), "wrong-input", corral.OBS_DIM - 1)
    write(Wrong(corral.OBS_DIM, corral.N_ACTIONS - 1), "wrong-output", corral.OBS_DIM)
    write(NanLogits(), "nan-logits", corral.OBS_DIM)
