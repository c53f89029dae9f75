"""The human-like herder through the bindings (`play_trials`/`run_trials` policy `humanlike`)
and `corral.analysis.humanlike` (the AAs beside it, ch. 7's overlap measures)."""

from collections import Counter

import numpy as np
import pandas as pd
import pytest

from corral import _corral
from corral.analysis import humanlike, traces

pytestmark = pytest.mark.xdist_group("humanlike")


def test_the_same_seed_plays_the_same_and_another_seed_another_human():
    a = _corral.play_trials(["humanlike", "sca"], conditions="random:3:515", seed=4)
    b = _corral.play_trials(["humanlike", "sca"], conditions="random:3:515", seed=4)
    c = _corral.play_trials(["humanlike", "sca"], conditions="random:3:515", seed=5)
    for x, y in zip(a, b):
        assert x["policies"] == y["policies"] and x["duration_s"] == y["duration_s"]
        np.testing.assert_array_equal(x["herders"], y["herders"])
    assert all(p["policies"][0].startswith("humanlike:") and p["policies"][1] == "sca" for p in a)
    differ = [not np.array_equal(x["herders"][: min(len(x["herders"]), len(z["herders"])), 0],
                                 z["herders"][: min(len(x["herders"]), len(z["herders"])), 0]) for x, z in zip(a, c)]
    assert all(differ), "another seed is another human-like herder"


def test_its_rules_follow_table_5_1_and_a_fixed_rule_is_kept():
    runs = _corral.run_trials(["humanlike", "humanlike"], conditions="random:300:77", time_limit_s=1.0)
    rules = Counter(p.split(":", 1)[1] for r in runs for p in r["policies"])
    share = rules["successive-collinear-closest-angle"] / sum(rules.values())
    assert 0.74 < share < 0.84, rules  # 298 / 378 = 0.788; 600 draws: SE 0.017
    assert rules["initial-furthest-cz"] > 0 and set(rules) <= {name for name, _ in humanlike_rules()}
    fixed = _corral.play_trials(["humanlike:other", "sca"], conditions="random:2:3", time_limit_s=5.0)
    assert all(p["policies"][0] == "humanlike:other" for p in fixed)


def humanlike_rules():
    # Table 5.1's rules (sim::humanlike::TABLE_5_1), as the names the selectors report.
    return [("successive-collinear-closest-angle", 298), ("initial-furthest-cz", 24), ("successive-closest-angle", 15),
            ("other", 10), ("successive-furthest-distance", 10), ("dynamic-collinear-closest-angle", 8),
            ("initial-furthest-distance", 6), ("initial-closest-distance", 4), ("initial-closest-cz", 2),
            ("dynamic-collinear-closest-distance", 1)]


def test_a_bad_rule_is_refused_by_name():
    with pytest.raises(ValueError, match="unknown human-like rule `nope`"):
        _corral.play_trials(["humanlike:nope", "sca"], conditions="random:1:1")


@pytest.fixture(scope="module")
def small():
    return humanlike.run("random:4:8181", aas=["heuristic"], refs=4, partners=2, stride=5, progress=False)


def test_every_herder_is_scored_against_the_reference_pairs(small):
    plays = small["plays"]
    # 4 rows x 2 slots x 4 reference pairs, and 4 rows x 2 slots x 2 partners for the heuristic.
    assert (plays.aa == "humanlike").sum() == 32 and (plays.aa == "heuristic").sum() == 16
    assert plays[list(humanlike.MEASURES)].apply(lambda c: c.between(0, 1).all()).all()
    assert plays[plays.aa == "heuristic"].policy.eq("sca").all()
    assert plays[plays.aa == "heuristic"].partner_policy.str.startswith("humanlike:").all()
    # The heuristic's binary trace is its path on the map of the reference pairs' same slot.
    row = plays[plays.aa == "heuristic"].iloc[0]
    refs = [_corral.play_trials(["humanlike", "humanlike"], conditions="random:4:8181", trial_ids=[int(row.trial_id)],
                                seed=humanlike.REF_SEED + k)[0] for k in range(4)]
    pol = ["humanlike", "humanlike"]
    pol[int(row.slot)] = "sca"
    mine = _corral.play_trials(pol, conditions="random:4:8181", trial_ids=[int(row.trial_id)],
                               seed=humanlike.PARTNER_SEED + int(row.partner))[0]
    m = traces.binary_map(traces.weighted_map([r["herders"][:, int(row.slot)] for r in refs]))
    assert row.binary == pytest.approx(traces.binary_trace(mine["herders"][:, int(row.slot)], m))
    assert row.duration_s == mine["duration_s"]


def test_units_contrasts_and_times(small):
    u = humanlike.units(small["plays"])
    assert len(u) == 2 * 4 * 2  # humanlike and heuristic, 4 rows, 2 slots
    s = humanlike.summarise(u)
    assert set(s.aa) == {"humanlike", "heuristic"} and (s[s.n_targets == "all"].n == 8).all()
    t = humanlike.times(small["plays"])
    assert t.set_index("aa").loc["humanlike", "plays"] == 16  # one team per row and reference pair
    assert t.set_index("aa").loc["heuristic", "plays"] == 16


def test_contrasts_are_paired_over_rows_and_slots():
    rng = np.random.default_rng(0)
    base = pd.DataFrame({"trial_id": np.repeat(np.arange(20), 2), "slot": np.tile([0, 1], 20), "n_targets": 4})
    noise = rng.normal(0, 0.2, len(base))
    a = base.assign(aa="heuristic", binary=0.5 + noise, decision_code=0.9, decision_thesis=0.99)
    b = base.assign(aa="hs-drl", binary=0.4 + noise + rng.normal(0, 0.01, len(base)), decision_code=0.9,
                    decision_thesis=0.99)
    c = humanlike.contrasts(pd.concat([a, b]), pairs=[("heuristic", "hs-drl")])
    r = c[c.n_targets == "all"].iloc[0]
    assert r.n == 40 and r.binary_mean == pytest.approx(0.1, abs=0.01)
    assert r.binary_p < 1e-10, "paired: the shared noise cancels"
    assert np.isnan(r.decision_code_p), "no difference at all: no test"


def test_the_command_writes_its_tables_and_figure(tmp_path):
    out = tmp_path / "hl"
    res = humanlike.main(["--conditions", "random:3:99", "--aas", "heuristic,plan", "--refs", "3", "--partners", "1",
                          "--out", str(out)])
    assert set(res["contrasts"].contrast) == {"heuristic - plan"}, "every pair of the AAs asked"
    for f in ("plays.csv", "units.csv", "summary.csv", "contrasts.csv", "times.csv", "summary.md", "meta.json",
              "humanlike.png", "humanlike.svg"):
        assert (out / f).is_file(), f
    assert "binary trace" in (out / "summary.md").read_text()
    assert res["meta"]["rows"] == 3
    with pytest.raises(SystemExit):
        humanlike.main(["--conditions", "random:2:1", "--refs", "1", "--aas", "heuristic", "--out", str(out)])
    with pytest.raises(SystemExit):
        humanlike.main(["--aas", "nope-model", "--out", str(out)])


def test_the_training_env_puts_the_human_like_herder_beside_the_learner():
    env = _corral.EventVecEnv("hs", 3, ["random:20:31"], seed=2, partner="humanlike")
    assert env.n_agents == 3 and env.agents_per_world == 1
    done = []
    while len(done) < 4:
        out = env.step(env.teacher_actions("sca"))
        done.extend(out["episodes"])
    assert sum(e["contained"] for e in done) >= 3, done
    with pytest.raises(ValueError, match="unknown policy `nobody`"):
        _corral.EventVecEnv("hs", 1, ["random:2:1"], partner="nobody")


def test_dagger_trains_beside_the_human_like_herder_only_in_hs_mode(tmp_path):
    from corral.train import dagger

    with pytest.raises(SystemExit):
        dagger.main(["--mode", "sp", "--partner", "humanlike", "--out", str(tmp_path / "x")])
    assert not (tmp_path / "x").exists(), "refused before it writes anything"
