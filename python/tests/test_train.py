"""A training smoke run through the entry point (`python -m corral.train ppo-v1`): a few
thousand PPO steps, exported to ONNX and reloaded."""

import json

import numpy as np
import onnxruntime as ort
import pytest

import corral
from corral import evaluate
from corral.train.__main__ import main as train_main

# Training smoke runs: left out by `scripts/test --quick`.
pytestmark = pytest.mark.slow


def test_training_exports_a_model_that_onnxruntime_and_tract_run(tmp_path):
    card = train_main(["ppo-v1", "--mode", "sp", "--steps", "4096", "--envs", "4", "--n-steps", "128", "--out", str(tmp_path),
                       "--bc-samples", "2000", "--bc-epochs", "2", "--checkpoint-every", "2048", "--time-limit", "20"])
    model = tmp_path / "sp-drl.onnx"
    on_disk = json.loads((tmp_path / "sp-drl.card.json").read_text())
    assert on_disk == card
    assert card["training"]["steps"] >= 4096 and card["training"]["warm_start"]["samples"] >= 2000
    assert card["opset"] == 18 and card["observation"]["dim"] == corral.OBS_DIM
    assert (tmp_path / "curve.csv").exists() and (tmp_path / "curve.svg").read_text().startswith("<?xml") and list((tmp_path / "checkpoints").glob("*.zip"))
    assert list((tmp_path / "tb").rglob("events.out.tfevents.*")), "TensorBoard logs"
    # Reloaded by both runtimes.
    obs = np.random.default_rng(0).normal(size=(64, corral.OBS_DIM)).astype(np.float32)
    logits = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"]).run(["logits"], {"obs": obs})[0]
    np.testing.assert_allclose(corral.OnnxPolicy(str(model)).logits(obs), logits, atol=1e-4)
    # And evaluated headless like a shipped one.
    results = evaluate.evaluate(str(model), conditions="C", time_limit_s=30.0, progress=False)
    assert results["partner_sca"]["trials"] == 48 and results["sca_with_sca"]["trials"] == 24
