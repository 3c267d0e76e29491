"""robosync.sweep: the engine's parallel sweep, row for row equal to single runs."""

import pytest

import robosync
from conftest import assert_same_bits

BASE = {"duration_s": 4.0, "metrics.settle_s": 2.0, "channel.loss_probability": 0.2}


def test_every_row_equals_the_run_of_its_point():
    grid = {"gains.follower.lambda1": [1.0, 2.5], "link.period_s": [0.02, 0.05]}
    rows = robosync.sweep(grid, seeds=2, set=BASE)
    assert [r["index"] for r in rows] == list(range(8))
    assert rows[0]["params"] == {"gains.follower.lambda1": 1.0, "link.period_s": 0.02}
    assert [r["seed"] for r in rows[:2]] == [0, 1]
    for row in rows:
        sets = dict(BASE, **row["params"])
        sets["channel.seed"] = row["seed"]
        run = robosync.run(set=sets)
        for robot, m in row["robots"].items():
            s = run.summary["robots"][robot]
            assert m["role"] == s["role"]
            for k in ("error_rms_m", "error_max_after_settle_m", "error_final_m"):
                assert_same_bits(m[k], s[k], k)
            assert_same_bits(m["energy_rad2_per_s"], s["energy_rad2_per_s"])
    # Seeds matter once frames are lost.
    f = [r["robots"]["follower"]["error_rms_m"] for r in rows[:2]]
    assert f[0] != f[1]


def test_an_invalid_point_refuses_the_sweep_with_the_field_named():
    with pytest.raises(robosync.SweepError, match="link.period_s"):
        robosync.sweep({"link.period_s": [0.02, -1.0]}, set=BASE)
    with pytest.raises(robosync.SweepError, match="seeds"):
        robosync.sweep({"channel.seed": [1, 2]})
