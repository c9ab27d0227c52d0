"""The batched episode runner, its statistics and ``ffire baseline``."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from baselines.agents.scripted import run_baseline
from baselines.agents.rollout import EpisodeLog, run_episodes
from baselines.agents.scripted import ClockwiseAgent, ClockwisePolicy
from ffire_marl.config import FireConfig
from ffire_marl.core import FireCore

CFG = FireConfig(grid_size=10)
SUMMARY_KEYS = {"mean_return", "std_return", "stderr_return", "min_return", "max_return",
                "death_rate", "containment_rate", "mean_length", "episodes", "steps_per_s"}


def test_exact_count_and_determinism():
    for n, B in [(1, 8), (7, 16), (50, 16), (100, 256)]:
        log = run_episodes(ClockwisePolicy(CFG, 1), CFG, n, num_envs=B, seed=1)
        assert len(log) == n == len(log.lengths) == len(log.died) == len(log.contained)
        assert log.returns.dtype == np.float64 and log.lengths.dtype == np.int64
        assert log.died.dtype == np.bool_ and log.contained.dtype == np.bool_
        assert log.total_steps == int(log.lengths.sum())
        again = run_episodes(ClockwisePolicy(CFG, 1), CFG, n, num_envs=B, seed=1)
        np.testing.assert_array_equal(log.returns, again.returns)
        np.testing.assert_array_equal(log.lengths, again.lengths)


def test_num_envs_1_equals_a_plain_single_env_loop():
    n = 25
    log = run_episodes(ClockwisePolicy(CFG, 9), CFG, n, num_envs=1, seed=4)
    core = FireCore(CFG, num_envs=1, seed=4)
    agent = ClockwiseAgent(CFG, 9)
    rets, lens, died, cont = [], [], [], []
    for _ in range(n):
        core.reset()
        r, d = 0.0, False
        while not core.done[0]:
            res = core.step(np.array([[agent.act(core.observe()[0, 0])]]))
            r += res.rewards[0, 0]
            d |= bool(res.died[0, 0])
        rets.append(r), lens.append(int(core.steps[0])), died.append(d)
        cont.append(bool(core.contained[0]))
    np.testing.assert_array_equal(log.returns, rets)
    np.testing.assert_array_equal(log.lengths, lens)
    np.testing.assert_array_equal(log.died, died)
    np.testing.assert_array_equal(log.contained, cont)


def test_returns_decompose_by_the_priority_rule():
    """contained, no death: 1000 (containment) + 1000 p (burnout) - 1 per other step."""
    log = run_episodes(ClockwisePolicy(CFG, 0), CFG, 300, num_envs=64, seed=0)
    ok = log.contained & ~log.died
    assert ok.mean() > 0.9
    p = (log.returns[ok] - 1000.0 + (log.lengths[ok] - 2)) / 1000.0
    assert np.all((p >= 0) & (p <= 1))
    np.testing.assert_allclose(p * 100, np.round(p * 100), atol=1e-9)  # multiples of 1/N²
    # a death costs 1000 (and the fire then burns on with no bulldozer: no burnout reward)
    assert np.all(log.returns[log.died] < 100)


def test_multi_bulldozer_return_is_mean_over_alive_at_step_start():
    cfg = FireConfig(grid_size=10, n_bulldozers=3, reward_sharing="individual")
    n = 12
    log = run_episodes(ClockwisePolicy(cfg, 2), cfg, n, num_envs=1, seed=5)
    core = FireCore(cfg, num_envs=1, seed=5)
    policy = ClockwisePolicy(cfg, 2)
    rets = []
    for _ in range(n):
        core.reset()
        r = 0.0
        while not core.done[0]:
            alive = core.alive[0].copy()
            res = core.step(policy(core.observe(), core))
            r += res.rewards[0][alive].mean()
        rets.append(r)
    np.testing.assert_allclose(log.returns, rets)


def test_summary_and_csv(tmp_path):
    log = run_episodes(ClockwisePolicy(CFG, 0), CFG, 40, num_envs=8, seed=0)
    s = log.summary()
    assert set(s) == SUMMARY_KEYS
    assert s["episodes"] == 40
    assert s["mean_return"] == pytest.approx(log.returns.mean())
    assert s["std_return"] == pytest.approx(log.returns.std(ddof=1))
    assert s["stderr_return"] == pytest.approx(s["std_return"] / math.sqrt(40))
    assert s["min_return"] <= s["mean_return"] <= s["max_return"]
    assert s["death_rate"] == pytest.approx(log.died.mean())
    assert s["containment_rate"] == pytest.approx(log.contained.mean())
    assert s["mean_length"] == pytest.approx(log.lengths.mean())
    assert s["steps_per_s"] > 0
    path = tmp_path / "eps.csv"
    log.to_csv(path)
    rows = list(csv.DictReader(open(path)))
    assert list(rows[0]) == ["episode", "return", "length", "died", "contained"]
    assert len(rows) == 40
    np.testing.assert_allclose([float(r["return"]) for r in rows], log.returns)
    assert [int(r["length"]) for r in rows] == log.lengths.tolist()


def test_empty_log_summary_is_nan_not_an_error():
    e = EpisodeLog(np.zeros(0), np.zeros(0, np.int64), np.zeros(0, bool), np.zeros(0, bool))
    s = e.summary()
    assert s["episodes"] == 0 and math.isnan(s["mean_return"])


@pytest.mark.parametrize("n", [0, -1])
def test_non_positive_episodes_refused(n):
    with pytest.raises(ValueError, match="positive"):
        run_episodes(ClockwisePolicy(CFG, 0), CFG, n)


def test_baseline_mean_near_the_authors():
    """2000 episodes (stderr ~6.4): the authors' 100,000 logged episodes average 1130.2."""
    s = run_baseline(CFG, 2000, seed=0).summary()
    assert abs(s["mean_return"] - 1130.2) < 35
    assert 0.01 < s["death_rate"] < 0.07
    assert s["containment_rate"] > 0.98


# -- CLI --------------------------------------------------------------------------------
def test_cli_json(capsys, tmp_path):
    from baselines.cli import main

    out = tmp_path / "b.csv"
    rc = main(["baseline", "--grid-size", "10", "--episodes", "30", "--seed", "0",
               "--num-envs", "8", "--json", "--out", str(out)])
    assert rc == 0
    captured = capsys.readouterr()
    obj = json.loads(captured.out)  # exactly one JSON object on stdout
    assert SUMMARY_KEYS <= set(obj)
    assert obj["episodes"] == 30 and obj["config"]["grid_size"] == 10
    assert len(list(csv.DictReader(open(out)))) == 30


def test_cli_text_and_variants(capsys):
    from baselines.cli import main

    rc = main(["baseline", "--episodes", "10", "--num-envs", "4", "--no-progress",
               "--n-bulldozers", "2", "--reward-mode", "sum", "--max-cycles", "30"])
    assert rc == 0
    text = capsys.readouterr().out
    for word in ("mean return", "stderr", "death rate", "containment rate", "mean length",
                 "steps/s"):
        assert word in text


@pytest.mark.parametrize("n", ["0", "-2", "x"])
def test_cli_refuses_non_positive_episodes(n):
    from baselines.cli import main

    with pytest.raises(SystemExit) as e:
        main(["baseline", "--episodes", n])
    assert e.value.code == 2
