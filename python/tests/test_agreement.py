"""`corral.analysis.agreement`: two learned AAs' agreement with SCA at decision events,
paired start by start."""

import json

import numpy as np
import pandas as pd
import pytest
from conftest import MODELS

from corral.analysis.agreement import compare, main, per_start


def frame(shares, events=10):
    return pd.DataFrame([{"trial_id": i // 2, "slot": i % 2, "agreement_events": s, "events": events, "contained": True, "duration_s": 60.0}
                         for i, s in enumerate(shares)])


def test_compare_pairs_the_same_starts():
    a = frame([1.0, 0.9, 0.8, 1.0])
    b = frame([0.9, 0.9, 0.7, np.nan])  # the last start has no event for B: not paired
    r = compare(a, b)
    assert r["starts"] == 3
    assert r["diff"] == pytest.approx((0.1 + 0.0 + 0.1) / 3)
    assert r["mean_a"] == pytest.approx(0.9) and r["mean_b"] == pytest.approx(2.5 / 3)
    assert r["pooled_a"] == pytest.approx(0.925), "every start's events, paired or not"
    # Rows in another order pair the same.
    assert compare(a.iloc[::-1], b)["diff"] == pytest.approx(r["diff"])
    same = compare(a, a)
    assert same["diff"] == 0 and same["t_p"] == 1.0 and same["wilcoxon_p"] == 1.0
    with pytest.raises(ValueError, match="at least two"):
        compare(frame([1.0]), frame([0.5]))


def test_the_shipped_models_compared_on_fresh_starts(tmp_path):
    hs, sp = MODELS / "hs-drl.onnx", MODELS / "sp-drl.onnx"
    r = main([str(hs), str(sp), "--conditions", "random:12:4711", "--out", str(tmp_path)])
    assert r["starts"] == 24
    assert r["diff"] == pytest.approx(r["mean_a"] - r["mean_b"])
    assert 0.5 < r["mean_a"] <= 1.0 and 0.5 < r["mean_b"] <= 1.0
    assert json.loads((tmp_path / "summary.json").read_text()) == r
    rows = pd.read_csv(tmp_path / "agreement.csv")
    assert len(rows) == 24 and set(rows.slot) == {0, 1}
    # The per-start shares are run_trials' own.
    direct = per_start(str(hs), "random:12:4711")
    assert np.allclose(sorted(rows.agreement_events_a), sorted(direct.agreement_events))
    with pytest.raises(SystemExit, match="no such model"):
        main([str(tmp_path / "none.onnx"), str(sp)])
