"""robosync.run against `robosync run`: the same numbers, bit for bit."""

import csv
import json
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import robosync
from conftest import ROOT, assert_same_bits

PAPER = ROOT / "scenarios" / "paper.toml"


@pytest.fixture(scope="module")
def paper_run():
    return robosync.run()


@pytest.fixture(scope="module")
def cli_paper(cli, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "paper"
    cli("run", "--out", out, "--json")
    return out


def without_wall_time(summary):
    s = dict(summary)
    assert isinstance(s.pop("wall_time_s"), float)
    return s


def test_paper_summary_equals_cli_summary_json_bit_for_bit(paper_run, cli_paper):
    cli_summary = json.loads((cli_paper / "summary.json").read_text())
    assert_same_bits(without_wall_time(paper_run.summary), without_wall_time(cli_summary))
    follower = paper_run.summary["robots"]["follower"]
    assert 0 < follower["error_max_after_settle_m"] < 0.05


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, data = rows[0], np.array([[float(x) for x in r] for r in rows[1:]])
    return {name: data[:, i] for i, name in enumerate(header)}


def test_series_matches_timeseries_csv(paper_run, cli_paper):
    table = read_csv(cli_paper / "timeseries.csv")
    for robot in paper_run.robot_ids:
        s = paper_run.series(robot)
        assert s["t_s"].dtype == np.float64
        np.testing.assert_array_equal(s["t_s"].view(np.uint64), table["t_s"].view(np.uint64))
        for col, values in s.items():
            if col == "t_s":
                continue
            expected = table[f"{robot}.{col}"]
            assert values.shape == expected.shape, col
            np.testing.assert_array_equal(values.view(np.uint64), expected.view(np.uint64), col)


def test_write_makes_the_cli_run_folder(paper_run, cli_paper, tmp_path):
    folder = paper_run.write(tmp_path / "run")
    names = sorted(p.name for p in folder.iterdir())
    assert names == sorted(p.name for p in cli_paper.iterdir())
    assert (folder / "timeseries.csv").read_bytes() == (cli_paper / "timeseries.csv").read_bytes()
    written = json.loads((folder / "summary.json").read_text())
    assert_same_bits(without_wall_time(written), without_wall_time(paper_run.summary))
    assert (folder / "states.png").stat().st_size > 1000


def test_a_scenario_is_a_preset_a_path_toml_text_or_a_dict(paper_run):
    import tomllib

    text = PAPER.read_text()
    expected = without_wall_time(paper_run.summary)
    for scenario in (PAPER, str(PAPER), text, tomllib.loads(text)):
        got = robosync.run(scenario)
        assert_same_bits(without_wall_time(got.summary), expected)


def test_set_overrides_like_the_cli(cli, tmp_path):
    r = robosync.run(set={"duration_s": 5.0, "metrics.settle_s": 2.5, "link.cipher": "aead"})
    out = tmp_path / "short"
    cli("run", "--out", out, "--set", "duration_s=5.0", "--set", "metrics.settle_s=2.5",
        "--set", 'link.cipher="aead"')
    cli_summary = json.loads((out / "summary.json").read_text())
    assert_same_bits(without_wall_time(r.summary), without_wall_time(cli_summary))
    listed = robosync.run(set=["duration_s=5.0", "metrics.settle_s=2.5", 'link.cipher="aead"'])
    assert_same_bits(without_wall_time(listed.summary), without_wall_time(r.summary))


def test_thread_count_does_not_change_the_results():
    sets = {"duration_s": 2.0, "metrics.settle_s": 1.0, "fleet.followers": 600}
    one = robosync.run(set=sets, threads=1)
    two = robosync.run(set=sets, threads=2)
    assert len(one.robot_ids) == 601  # the paper's leader and 600 generated followers
    assert_same_bits(without_wall_time(one.summary), without_wall_time(two.summary))


def test_a_bad_field_raises_with_the_field_named():
    with pytest.raises(robosync.ScenarioError) as e:
        robosync.run(set={"link.period_s": -0.02})
    assert "link.period_s" in str(e.value)
    assert "nothing was run" in str(e.value)
    assert any(f[0] == "link.period_s" for f in e.value.fields)
    assert isinstance(e.value, ValueError)


def test_an_unknown_field_in_a_dict_raises_with_its_path():
    import tomllib

    tree = tomllib.loads(PAPER.read_text())
    tree["link"]["perod_s"] = 0.02
    with pytest.raises(robosync.ScenarioError, match=r"link\.perod_s|perod_s") as e:
        robosync.run(tree)
    assert str(e.value).startswith("in the scenario dict:")


def test_bad_toml_and_missing_files():
    with pytest.raises(robosync.ScenarioError, match="not valid TOML"):
        robosync.run("duration_s = = 3\n")
    with pytest.raises(OSError, match="no-such-scenario.toml"):
        robosync.run("no-such-scenario.toml")
    with pytest.raises(robosync.ScenarioError, match="unknown preset"):
        robosync.run(preset="nope")
    with pytest.raises(KeyError, match="no robot"):
        robosync.run(set={"duration_s": 1.0, "metrics.settle_s": 0.5}).series("nobody")


CHILD_SETS = ('{"duration_s": 2e4, "fleet.followers": 2000, "link.cipher": "none", '
              '"output.record_period_s": 1000.0}')


def interrupt_child(call):
    """Runs `call` (Python source using `sets`) in a child process, sends it SIGINT once it
    is under way and returns what the child printed: "interrupted" when KeyboardInterrupt
    came out of the call. Each call is about ten minutes of work at full speed: without the
    stop, the child runs into the timeout and the test fails."""
    child = textwrap.dedent(f"""
        import robosync, sys
        sets = {CHILD_SETS}
        print("running", flush=True)
        try:
            {call}
        except KeyboardInterrupt:
            print("interrupted", flush=True)
            sys.exit(0)
        print("finished", flush=True)
    """)
    p = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "running"
        time.sleep(0.5)  # let the engine start (not a measurement)
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0
    return out.strip()


def test_ctrl_c_stops_a_long_run():
    assert interrupt_child("robosync.run(set=sets)") == "interrupted"


def test_ctrl_c_stops_a_long_sweep():
    call = 'robosync.sweep({"gains.follower.lambda1": [1.0, 2.0]}, set=dict(sets, duration_s=3000.0))'
    assert interrupt_child(call) == "interrupted"
