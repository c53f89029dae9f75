"""`python -m corral.evaluate`: the figures of a model on a condition file, and how far the
file resolves a median (`--ci`: a bootstrap over its rows)."""

import json

import pytest
from conftest import MODELS

from corral.evaluate import main, median_ci


def test_median_ci_resamples_rows_with_their_trials_together():
    # Each row's two trials straddle 5 s: any resample of rows has median 5 exactly (if the
    # trials were drawn one by one, some resamples would be all 0 or all 10).
    assert median_ci([[0.0, 10.0], [10.0, 0.0]], 2000) == [5.0, 5.0]
    assert median_ci([[7.0] * 5], 100) == [7.0, 7.0]
    lo, hi = median_ci([[float(x) for x in range(1, 25)]], 5000, seed=3)
    assert 1.0 <= lo < 12.5 < hi <= 24.0, (lo, hi)
    assert median_ci([[float(x) for x in range(1, 25)]], 5000, seed=3) == [lo, hi], "seeded: the same interval"
    with pytest.raises(ValueError, match="one trial per row"):
        median_ci([[1.0, 2.0], [1.0]], 10)
    with pytest.raises(ValueError, match="at least one resample"):
        median_ci([[1.0]], 0)


def test_evaluate_reports_an_interval_around_each_median_and_writes_it_to_the_card(tmp_path, capsys):
    model = tmp_path / "sp-drl.onnx"
    model.write_bytes((MODELS / "sp-drl.onnx").read_bytes())
    (tmp_path / "sp-drl.card.json").write_text((MODELS / "sp-drl.card.json").read_text())
    plain = main([str(model), "--conditions", "C"])
    r = main([str(model), "--conditions", "C", "--ci", "500", "--write-card"])
    for name in ("partner_sca", "partner_self", "sca_with_sca"):
        lo, hi = r[name]["median_ci95_s"]
        assert lo <= r[name]["median_completion_s"] <= hi and lo < hi, (name, r[name])
        assert {k: v for k, v in r[name].items() if k != "median_ci95_s"} == plain[name], "the interval changes no other figure"
    assert r["median_ci"]["resamples"] == 500
    assert json.loads((tmp_path / "sp-drl.card.json").read_text())["evaluation"]["partner_sca"]["median_ci95_s"] == r["partner_sca"]["median_ci95_s"]
    assert "95% CI" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="--ci"):
        main([str(model), "--ci", "-1"])


def test_the_figures_name_the_period_they_were_measured_at(tmp_path):
    from corral.train.retime import retime

    model = tmp_path / "hs-drl.onnx"
    model.write_bytes((MODELS / "hs-drl.onnx").read_bytes())
    (tmp_path / "hs-drl.card.json").write_text((MODELS / "hs-drl.card.json").read_text())
    shipped = json.loads((MODELS / "hs-drl.card.json").read_text())["evaluation"]
    at_1 = main([str(model), "--conditions", "C"])
    assert at_1["decision_period_s"] == shipped["decision_period_s"] == 1.0
    assert at_1["partner_sca"]["median_completion_s"] == shipped["partner_sca"]["median_completion_s"]
    retime(model, 2.0)
    at_2 = main([str(model), "--conditions", "C"])
    assert at_2["decision_period_s"] == 2.0
    assert at_2["partner_sca"]["decision_events"] < at_1["partner_sca"]["decision_events"]
    assert at_2["partner_sca"]["median_completion_s"] != at_1["partner_sca"]["median_completion_s"]
