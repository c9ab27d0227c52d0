"""Train one of the four learners over R seeds at once: :class:`Trainer`.

The R runs of a setting are stacked: one ``FireCore`` with R environments (env r is
run r's), one stacked network/target/Adam (:mod:`baselines.learner`), one stacked
replay (:mod:`baselines.replay`, one buffer per run) and one random stream per run. All
runs step together; a run whose episode ends is reset alone, and a run that has played
all its episodes stops (stops stepping, training and drawing random numbers) while the
others go on. Every run draws only from its own streams, all derived from its seed, so
run r's episodes do not depend on which other runs share the stack.

Per step, for every playing run: act (ε-greedy, batched over runs) -> env step ->
(SARSA: choose a' in s' now, with the same ε-greedy policy; it is the action taken
next) -> store (s, a, r, s', a', terminal) -> one minibatch update once the run's buffer
holds more than ``batch_size`` transitions -> target refresh every 20 steps.

Demonstrations: with ``--demos K`` each run generates its own K successful scripted
episodes (``baselines.demos.generate_demos``, seeded from the run seed), as the
authors' runs each collected their own; ``--demos-file F`` loads one file and prefills
every run with the same transitions.

Seeds: run seed s is expanded into independent sub-streams, one per :class:`Stream`
(its environment, its exploration and sampling, its initial weights, its
demonstrations), each ``derive_seed([s, tag])``.

Processes, checkpoints and the run folder: :mod:`baselines.runs`.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
import torch

from baselines.agents.demos import generate_demos
from baselines.agents.rollout import RunningEpisodes
from baselines.learning.config import LearnerConfig
from baselines.learning.learner import StackedLearner
from baselines.learning.replay import Batch, RunStreams, StackedReplay
from ffire_marl.config import FireConfig
from ffire_marl.core import N_ACTIONS, FireCore
from ffire_marl.rng import derive_seed


class Stream(IntEnum):
    """The sub-streams of a run seed (the baseline's runs use their own)."""

    ENV = 1
    AGENT = 2
    INIT = 3
    DEMOS = 4
    BASELINE = 5


def stream_words(seed: int, stream: Stream) -> list[int]:
    """The entropy of sub-stream ``stream`` of run seed ``seed`` (any int)."""
    return [int(seed) & (2**63 - 1), int(stream)]


def stream_seed(seed: int, stream: Stream) -> int:
    """A 63-bit seed for sub-stream ``stream`` of run seed ``seed``."""
    return derive_seed(stream_words(seed, stream), bits=63)


class TrainerError(ValueError):
    """A trainer that cannot be built (bad seeds, a multi-bulldozer config) or a state
    that does not fit it."""


class Trainer:
    """R stacked runs of one learner configuration; see the module docstring."""

    def __init__(self, fire: FireConfig, learner: LearnerConfig, seeds: list[int], episodes: int,
                 demos=None):
        """``demos``: None, an int (episodes generated per run), or a Transitions object
        (the same transitions prefilled into every run)."""
        if fire.n_bulldozers != 1:
            raise TrainerError("the learners are single-agent: n_bulldozers must be 1")
        self.fire, self.lcfg = fire, learner
        self.seeds = [int(s) for s in seeds]
        self.R = R = len(self.seeds)
        if R < 1:
            raise TrainerError("at least one seed is needed")
        self.episodes = int(episodes)
        N, C = fire.grid_size, fire.n_planes
        self.D = C * N * N
        self.sarsa = learner.target_rule == "sarsa"

        self.core = FireCore(fire, num_envs=R)
        self.core.seed_each([stream_seed(s, Stream.ENV) for s in self.seeds])
        self.learner = StackedLearner(learner, R, self.D,
                                      init_seeds=[stream_words(s, Stream.INIT) for s in self.seeds],
                                      n_planes=C)
        self.replay = StackedReplay(R, self.D, learner.replay_capacity, learner.replay_mode)
        self.streams = RunStreams([stream_words(s, Stream.AGENT) for s in self.seeds])
        self.batch = Batch(R, learner.batch_size, self.D)
        self._prefill(demos)

        self.iteration = 0
        self.episodes_done = np.zeros(R, np.int64)
        self.env_steps = np.zeros(R, np.int64)
        self.episode = RunningEpisodes(R)
        self.act = np.zeros(R, np.int64)
        self.started = False
        self.updates = 0
        self._obs = np.zeros((R, 1, C, N, N), np.int8)
        self._next_obs = np.zeros((R, 1, C, N, N), np.int8)
        self._a2 = np.zeros(R, np.int64)
        self._x = torch.zeros(R, 1, self.D)

    def _prefill(self, demos) -> None:
        self.demo_transitions = np.zeros(self.R, np.int64)
        if demos is None or (isinstance(demos, (int, np.integer)) and demos == 0):
            return
        if isinstance(demos, (int, np.integer)):
            for r, s in enumerate(self.seeds):
                tr = generate_demos(self.fire, int(demos), seed=stream_seed(s, Stream.DEMOS))
                self._prefill_run(r, tr)
        else:
            for r in range(self.R):
                self._prefill_run(r, demos)

    def _prefill_run(self, r: int, tr) -> None:
        self.replay.prefill(r, tr.obs, tr.actions, tr.rewards, tr.next_obs, tr.next_actions,
                            tr.dones)
        self.demo_transitions[r] = len(tr.actions)

    # -- acting ----------------------------------------------------------------------------
    def _select(self, obs: np.ndarray, mask: np.ndarray, out: np.ndarray) -> np.ndarray:
        """ε-greedy actions of the runs in ``mask`` for observations ``obs`` (R,1,C,N,N)."""
        self._x.copy_(torch.from_numpy(obs.reshape(self.R, 1, self.D)))
        greedy = self.learner.greedy(self._x)[:, 0]
        eps = self.lcfg.epsilon(self.episodes_done)
        return self.streams.eps_greedy(greedy, eps, mask, out, N_ACTIONS)

    def start(self) -> None:
        self.core.reset()
        self.core.observe(self._obs)
        self._select(self._obs, self.active, self.act)
        self.started = True

    @property
    def active(self) -> np.ndarray:
        return self.episodes_done < self.episodes

    @property
    def finished(self) -> bool:
        return bool(np.all(self.episodes_done >= self.episodes))

    def step(self) -> list[tuple[int, int, float, int, bool, bool]]:
        """One environment step of every playing run; returns the episodes that ended
        as (run, episode, return, length, died, contained)."""
        if not self.started:
            self.start()
        cfg = self.lcfg
        active = self.active
        core = self.core
        res = core.step(self.act.reshape(self.R, 1))
        rew = res.rewards[:, 0]
        self.episode.add(active, rew, res.died[:, 0])
        self.env_steps[active] += 1
        core.observe(self._next_obs)
        term = res.terminated
        done = term | res.truncated
        a2 = self._a2
        a2[:] = 0
        if self.sarsa:  # a' is chosen now (before this step's update), as the authors did
            self._select(self._next_obs, active & ~term, a2)
        self.replay.add(active, self._obs, self.act, rew.astype(np.float32), self._next_obs,
                        a2, term)
        train = active & (self.replay.sizes() > cfg.batch_size)
        if train.any():
            self.replay.sample_into(self.streams, train, self.batch)
            self.learner.update(self.batch, train)
            self.updates += int(train.sum())
        if cfg.target_update_unit == "steps":
            refresh = active & (self.env_steps % cfg.target_update == 0)
            if refresh.any():
                self.learner.refresh_target(refresh)

        ended_runs = np.flatnonzero(active & done)
        ended = []
        for r in ended_runs:
            ended.append((int(r), int(self.episodes_done[r]), float(self.episode.ret[r]),
                          int(self.episode.length[r]), bool(self.episode.died[r]),
                          bool(core.contained[r])))
        reset = np.zeros(self.R, np.bool_)
        if len(ended_runs):
            self.episodes_done[ended_runs] += 1
            self.episode.clear(ended_runs)
            if cfg.target_update_unit == "episodes":
                refresh = np.zeros(self.R, np.bool_)
                refresh[ended_runs] = self.episodes_done[ended_runs] % cfg.target_update == 0
                if refresh.any():
                    self.learner.refresh_target(refresh)
            reset[ended_runs] = self.episodes_done[ended_runs] < self.episodes
            if reset.any():
                core.reset(reset)
            core.observe(self._obs)
        else:
            self._obs, self._next_obs = self._next_obs, self._obs
        playing = self.active
        if self.sarsa:
            self.act[:] = a2
            if reset.any():
                self._select(self._obs, reset, self.act)
        else:
            self._select(self._obs, playing, self.act)
        self.iteration += 1
        return ended

    # -- state -----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return dict(
            seeds=list(self.seeds), episodes=self.episodes, iteration=self.iteration,
            started=self.started, updates=self.updates,
            episodes_done=self.episodes_done.copy(), env_steps=self.env_steps.copy(),
            ep_return=self.episode.ret.copy(), ep_len=self.episode.length.copy(),
            ep_died=self.episode.died.copy(), act=self.act.copy(), obs=self._obs.copy(),
            demo_transitions=self.demo_transitions.copy(),
            learner=self.learner.state_dict(), replay=self.replay.state_dict(),
            streams=self.streams.state.copy(),
            core=self.core.state_dict(),
        )

    def load_state_dict(self, d: dict) -> None:
        if list(d["seeds"]) != self.seeds or int(d["episodes"]) != self.episodes:
            raise TrainerError("the state was saved for other seeds or episode count")
        try:  # first: nothing is restored from a state that holds another network
            self.learner.load_state_dict(d["learner"])
        except ValueError as e:  # a CNN checkpoint loaded as an MLP, ...
            raise TrainerError(str(e)) from None
        self.iteration = int(d["iteration"])
        self.started = bool(d["started"])
        self.updates = int(d["updates"])
        for k in ("episodes_done", "env_steps", "act", "demo_transitions"):
            getattr(self, k)[:] = d[k]
        self.episode.ret[:], self.episode.length[:], self.episode.died[:] = (
            d["ep_return"], d["ep_len"], d["ep_died"])
        self._obs[:] = d["obs"]
        self.replay.load_state_dict(d["replay"])
        self.streams.state[:] = d["streams"]
        try:
            self.core.load_state_dict(d["core"])
        except ValueError as e:
            raise TrainerError(str(e)) from None
