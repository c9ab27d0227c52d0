"""The benchmark's SB3 cells: MaskablePPO's training episodes counted as for every
learner, and the trained shared policy played by our own episode runner."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

from baselines.agents.rollout import run_episodes  # noqa: E402
from baselines.experiments.multi.cells import LEARNERS, Cell, cell_fire_config, cells  # noqa: E402
from baselines.experiments.multi.sb3_cell import EpisodeRecorder, train_seed  # noqa: E402


def step(rec: EpisodeRecorder, rewards, alive, died, contained, done) -> None:
    """One VecEnv step of ``rec``'s grids as SB3 hands it to a callback: flat over the
    grids' sub-envs, one info dict per bulldozer."""
    k = rec.k
    infos = [dict(alive=bool(a), died=bool(d), contained=bool(contained[i // k]))
             for i, (a, d) in enumerate(zip(np.ravel(alive), np.ravel(died)))]
    rec.locals = dict(rewards=np.ravel(rewards).astype(np.float32),
                      dones=np.repeat(np.asarray(done), k), infos=infos)
    assert rec._on_step()


def test_recorder_counts_the_team_return_over_bulldozers_alive_at_each_step():
    rec = EpisodeRecorder(grids=2, k=2)
    # grid 0: bulldozer 1 dies on step 2 (its -1001 shared by the two alive at its start),
    # step 3 counts bulldozer 0 alone and ends the episode, contained; grid 1 plays on
    step(rec, [[-1, -1], [0, 0]], [[1, 1], [1, 1]], [[0, 0], [0, 0]], [0, 0], [False, False])
    step(rec, [[-1, -1001], [0, 0]], [[1, 0], [1, 1]], [[0, 1], [0, 0]], [0, 0], [False, False])
    step(rec, [[1500, 0], [2, 2]], [[1, 1], [1, 1]], [[0, 0], [0, 0]], [1, 0], [True, False])
    assert rec.rows == [(-1 - 501 + 1500, 3, True, True)]
    assert rec.running.length.tolist() == [0, 3] and rec.running.ret[1] == 2
    assert rec.alive_before[0].all()  # the next episode starts with every bulldozer


def test_a_trained_shared_policy_plays_masked_through_our_runner():
    fire = cell_fire_config(Cell("wildland-wind", 10, 2, "sb3-ppo"))
    rows, policy = train_seed(fire, 3, 256, grids=2, n_steps=64)
    # two rollouts of 2 grids x 64 steps: the episodes logged fit in them
    assert rows and sum(length for _, length, _, _ in rows) <= 2 * 2 * 64
    log = run_episodes(policy, fire, 8, num_envs=4, seed=1)
    assert len(log) == 8 and not log.died.any()  # masked: never into fire


def test_the_sb3_learner_has_its_cells():
    assert LEARNERS["sb3-ppo"].kind == "sb3"
    # the second edition's budget leaves it one cell; named with the first, all its N and k
    assert [c.name for c in cells(learners=("sb3-ppo",))] == ["wildland-wind_N14_k4_sb3-ppo"]
    assert {c.name for c in cells(learners=("sb3-ppo",), edition_number=1)} == {
        f"{s}_N{n}_k{k}_sb3-ppo" for s in ("wildland-wind", "paper") for n in (14, 20)
        for k in (1, 2, 4)}


def test_a_library_cell_runs_seed_by_seed_and_resumes_at_the_seed_it_was_on(tmp_path, monkeypatch):
    import json

    from baselines.agents.heuristics import make_heuristic
    from baselines.experiments.multi import sb3_cell
    from baselines.experiments.multi.benchmark import library_seed, run_cell
    from baselines.experiments.multi.cells import Protocol
    from baselines.experiments.suite import RESULTS, WORK_DIR

    cell = Cell("paper", 14, 1, "sb3-ppo")
    fire = cell_fire_config(cell)
    protocol = Protocol(seeds=2, frames=100, eval_episodes=2)
    calls = []

    def fake(fire_, seed, frames, **_):  # two episodes per seed, the clockwise agent plays
        calls.append(seed)
        assert fire_ == fire and frames == protocol.frames
        return [(1.0 * seed, 10, False, True), (2.0, 20, True, False)], make_heuristic(
            "clockwise", fire, 0)

    monkeypatch.setattr(sb3_cell, "train_seed", fake)
    options = {"fire": {}, "learner": {}}
    r = run_cell(str(tmp_path), cell, protocol.to_dict(), options)
    assert calls == [library_seed(0), library_seed(1)]
    assert r["env_steps"] == [30, 30] and r["episodes"] == [2, 2] and r["learner_kind"] == "sb3"
    # a cell stopped after its first seed restarts at the second
    (tmp_path / RESULTS / f"{cell.name}.json").unlink()
    (tmp_path / WORK_DIR / cell.name / "seed_1.json").unlink()
    calls.clear()
    again = run_cell(str(tmp_path), cell, protocol.to_dict(), options)
    assert calls == [library_seed(1)]
    assert {k: again[k] for k in ("final_mean", "eval_return")} == {
        k: r[k] for k in ("final_mean", "eval_return")}
    saved = json.loads((tmp_path / WORK_DIR / cell.name / "seed_0.json").read_text())
    assert saved["identity"] == r["identity"]
