"""onnxruntime and the Rust/tract path (what the server runs) choose the same actions."""

import numpy as np
import onnxruntime as ort
import pytest

import corral
from corral.export import masked_argmax

from conftest import MODELS


def observations(n: int, seed: int, version: str = corral.LAYOUT_VERSION):
    """Half from real episodes (self-play, in the model's layout: v1 every 0.25 s, v2 at
    decision events), half random; random masks with action 0 allowed."""
    rng = np.random.default_rng(seed)
    v2 = version == corral.LAYOUT_VERSION_V2
    env = corral.EventVecEnv("sp", 8, ["A", "B", "C"], seed=seed) if v2 else corral.VecEnv("sp", 8, ["A", "B", "C"], seed=seed)
    real, real_masks = [], []
    while sum(len(o) for o in real) < n // 2:
        if v2:
            d = env.observe()
            obs, masks = d["obs"][d["deciding"]], d["masks"][d["deciding"]]
            act = env.teacher_actions("sca")
        else:
            obs, masks = env.observe()
            act = env.reference_actions()
        real.append(obs)
        real_masks.append(masks)
        env.step(act)
    real = np.concatenate(real)[: n // 2]
    real_masks = np.concatenate(real_masks)[: n // 2]
    rand = rng.normal(0, 0.6, size=(n - len(real), real.shape[1])).astype(np.float32)
    rand_masks = rng.random((len(rand), corral.N_ACTIONS)) < 0.6
    rand_masks[:, 0] = True
    return np.concatenate([real, rand]), np.concatenate([real_masks, rand_masks])


@pytest.mark.parametrize("name", ["hs-drl", "sp-drl"])
def test_onnxruntime_and_tract_choose_the_same_actions(name):
    path = MODELS / f"{name}.onnx"
    version = corral.OnnxPolicy(str(path)).card()["observation"]["version"]
    obs, masks = observations(10_000, seed=3, version=version)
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
    assert card["name"] == name and card["observation"]["version"] in (corral.LAYOUT_VERSION, corral.LAYOUT_VERSION_V2)
