"""onnxruntime and the Rust/tract path (what the server runs) choose the same actions."""

import numpy as np
import onnxruntime as ort
import pytest

import corral
from corral.export import masked_argmax

from conftest import MODELS


def observations(n: int, seed: int):
    """Half from real episodes (both modes), half random; random masks with action 0 allowed."""
    rng = np.random.default_rng(seed)
    env = corral.VecEnv("sp", 8, ["A", "B", "C"], seed=seed)
    real, real_masks = [], []
    while sum(len(o) for o in real) < n // 2:
        obs, masks = env.observe()
        real.append(obs)
        real_masks.append(masks)
        act = env.reference_actions()
        env.step(act)
    real = np.concatenate(real)[: n // 2]
    real_masks = np.concatenate(real_masks)[: n // 2]
    rand = rng.normal(0, 0.6, size=(n - len(real), corral.OBS_DIM)).astype(np.float32)
    rand_masks = rng.random((len(rand), corral.N_ACTIONS)) < 0.6
    rand_masks[:, 0] = True
    return np.concatenate([real, rand]), np.concatenate([real_masks, rand_masks])


@pytest.mark.parametrize("name", ["hs-drl", "sp-drl"])
def test_onnxruntime_and_tract_choose_the_same_actions(name):
    path = MODELS / f"{name}.onnx"
    obs, masks = observations(10_000, seed=3)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    ort_logits = sess.run(["logits"], {"obs": obs})[0]
    tract = corral.OnnxPolicy(str(path))
    tract_actions = tract.act(obs, masks)
    ort_actions = masked_argmax(ort_logits, masks)
    assert len(tract_actions) == 10_000
    assert np.array_equal(ort_actions, tract_actions), f"{(ort_actions != tract_actions).sum()} of 10000 differ"
    assert masks[np.arange(len(obs)), tract_actions].all(), "a masked action was chosen"
    np.testing.assert_allclose(tract.logits(obs), ort_logits, atol=1e-4)
    card = tract.card()
    assert card["name"] == name and card["observation"]["version"] == corral.LAYOUT_VERSION
