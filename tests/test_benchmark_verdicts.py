"""The benchmark's verdicts, goals and trends (baselines/experiments/multi/verdicts.py):
exact cases by hand and a property of the verdict over random seeds."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.experiments.multi.report import goal_lines
from baselines.experiments.multi.verdicts import (PAPER_GAP, TREND_WINDOW, best_against, compare,
                                                  every_against, goals, trend, trend_reading,
                                                  verdict)
from baselines.experiments.statistics import welch_difference


def cell(learner, greedy, scenario="wildland-wind", n=14, k=4, kind=None, training=None):
    heuristic = learner in ("team", "clockwise")
    return dict(scenario=scenario, grid_size=n, n_bulldozers=k, learner=learner,
                learner_kind=kind or ("heuristic" if heuristic else "value"),
                eval_return=greedy, final_mean=greedy if training is None else training)


def test_the_best_learner_is_picked_by_greedy_return_on_the_test_fires():
    team = cell("team", [10.0, 11.0, 12.0])
    low_greedy_high_training = cell("ds", [1.0, 2.0, 3.0], training=[50.0, 50.0, 50.0])
    high_greedy = cell("mdq", [9.0, 10.0, 11.0], training=[0.0, 1.0, 2.0])
    (c,) = best_against([team, low_greedy_high_training, high_greedy])
    assert c.learned is high_greedy and c.reference is team
    assert c.test["diff"] == pytest.approx(-1.0) and c.verdict == "ties"
    assert c.train["diff"] == pytest.approx(-10.0)
    assert c.gap == pytest.approx(1 / 11)
    # a cell without the reference, or with heuristics only, gives no comparison
    assert best_against([high_greedy]) == [] and best_against([team, cell("clockwise", [1.0, 2.0])]) == []


def test_every_learner_against_the_clockwise_agents_of_its_own_cell():
    rows = [cell("clockwise", [5.0, 6.0, 7.0]), cell("mdq", [20.0, 21.0, 22.0]),
            cell("ds", [1.0, 2.0, 3.0]), cell("clockwise", [100.0, 100.0, 101.0], n=20),
            cell("ds", [1.0, 2.0, 3.0], n=20), cell("mdq", [0.0, 1.0, 2.0], k=2)]
    got = {(c.learned["learner"], c.learned["grid_size"]): c.verdict
           for c in every_against(rows, "clockwise", "wildland-wind", 4)}
    assert got == {("mdq", 14): "beats", ("ds", 14): "loses", ("ds", 20): "loses"}


def test_the_three_goals_by_hand():
    rows = [cell("team", [10.0, 11.0, 12.0], k=1), cell("mdq", [19.0, 20.0, 21.0], k=1),
            cell("team", [100.0, 100.5, 101.0], scenario="paper"),
            cell("mdq", [96.0, 96.5, 97.0], scenario="paper"),
            cell("clockwise", [0.0, 1.0, 2.0]), cell("mdq", [5.0, 6.0, 7.0])]
    first, second, third = goals(rows)
    assert first.met and second.met and third.met  # gap 4/100.5 < 5 %
    rows[3] = cell("mdq", [94.0, 94.5, 95.0], scenario="paper")  # gap 6/100.5
    assert not goals(rows)[2].met and PAPER_GAP == 0.05
    rows.append(cell("ds", [0.0, 1.0, 2.0]))  # ties the clockwise agents
    assert not goals(rows)[1].met
    assert [g.met for g in goals([cell("team", [1.0, 2.0], k=1)])] == [None, None, None]


def test_the_goal_table_says_so_far_until_every_cell_has_run():
    rows = [cell("team", [10.0, 11.0, 12.0], k=1), cell("mdq", [0.0, 1.0, 2.0], k=1)]
    partial, complete = goal_lines(rows, False, "g"), goal_lines(rows, True, "g")
    assert "| not met so far | 0 of 1 cells beaten" in partial[4]
    assert "| **missed** |" in complete[4] and complete[5].endswith("| not yet run | – |")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-2000, 2000), min_size=2, max_size=8),
       st.lists(st.floats(-2000, 2000), min_size=2, max_size=8))
def test_the_verdict_turns_with_the_sides_and_agrees_with_the_interval(a, b):
    ab, ba = compare(cell("mdq", a), cell("team", b)), compare(cell("mdq", b), cell("team", a))
    flip = {"beats": "loses", "loses": "beats", "ties": "ties", "–": "–"}
    assert flip[ab.verdict] == ba.verdict
    d = welch_difference(a, b)
    if not math.isnan(d["ci_low"]):
        assert (ab.verdict == "beats") == (d["ci_low"] > 0)
        assert (ab.verdict == "loses") == (d["ci_high"] < 0)
    assert verdict(dict(diff=1.0, ci_low=math.nan, ci_high=math.nan)) == "–"


def test_the_trend_compares_the_last_fifth_of_env_steps_with_the_fifth_before():
    steps = [10 * i for i in range(1, 11)]  # blocks ending at 10, 20, ..., 100 env steps
    rising = dict(curve_steps=[steps, steps], curve_return=[list(range(10)), [2 * x for x in range(10)]])
    st = trend(rising)  # seed 0: mean(8, 9) - mean(6, 7) = 2; seed 1: 4
    assert (st["n"], st["mean"]) == (2, 3.0) and trend_reading(st) == "level"  # t(1) is wide
    three = dict(curve_steps=[steps] * 3, curve_return=[list(range(10)), list(range(1, 11)),
                                                        [x + 0.1 * (x >= 8) for x in range(10)]])
    assert trend_reading(trend(three)) == "still rising"  # changes 2, 2, 2.1
    falling = dict(curve_steps=[steps] * 3, curve_return=[list(range(10, 0, -1))] * 2
                   + [[10 - x - 0.1 * (x >= 8) for x in range(10)]])
    assert trend_reading(trend(falling)) == "falling"
    # a seed whose curve has no block in one window is left out; none at all: no trend
    assert trend(dict(curve_steps=[[100]], curve_return=[[5.0]])) is None
    assert trend_reading(None) == "–" and TREND_WINDOW == 0.2
