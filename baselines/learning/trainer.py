"""Train one of the four learners over R seeds at once: :class:`Trainer`.

The R runs of a setting are stacked: one vector env with a fire per run (run r's), one
stacked network/target/Adam (:mod:`baselines.learning.learner`), one stacked replay
(:mod:`baselines.learning.replay`, one buffer per run) and one random stream per run.
All runs step together; a run whose episode ends is reset alone, and a run that has
played all its episodes stops training and drawing random numbers while the others go
on (its fire is still reset and stepped, unrecorded, so that the env never steps a
finished sub-env). Every run draws only from its own streams, all derived from its
seed, so run r's episodes do not depend on which other runs share the stack.

The env is a Gymnasium vector env with one sub-env per bulldozer (by default
:class:`ffire_marl.vector_env.ForestFireVectorEnv`, autoreset ``Disabled``; any env
that passes :func:`check_env` will do). With k bulldozers the run's one network is
shared by them: each acts on its own observation, and each living bulldozer's
transition goes into the run's replay, bulldozer by bulldozer; a dead bulldozer's last
transition is terminal, and it stores nothing until the episode ends. The reward is the
one the env pays each bulldozer (the team's, by default). An episode's return is the
team's, as ``ffire baseline`` and ``ffire evaluate`` count it
(:func:`baselines.agents.rollout.team_reward`; at k = 1, the paper's return).

Per step, for every playing run: act (ε-greedy, batched over runs and bulldozers) ->
env step -> (SARSA: choose a' in s' now, with the same ε-greedy policy; it is the action
taken next) -> store (s, a, r, s', a', terminal) per living bulldozer -> **one**
minibatch update once the run's buffer holds more than ``batch_size`` transitions
(whatever k: k bulldozers fill the buffer k times as fast for the same updates) ->
target refresh every 20 steps. At k = 1 this is the paper's loop, bit for bit.

VDN (``mixer="vdn"``, k > 1, team rewards): the same acting and the same one update per
step, but each step stores **one joint transition** per playing run (the k observations,
actions and next actions, the team reward, the team's done and the alive masks before
and after the step; :class:`~baselines.learning.replay.StackedReplay` with ``agents=k``)
and the learner regresses the sum of the living bulldozers' Qs on the team's target
(:mod:`baselines.learning.learner`). Team demonstrations are regrouped into joint
transitions (:func:`joint_demos`).

Action masks (``action_mask``, :mod:`baselines.learning.masks`): the env's
``info["action_mask"]`` of every state is kept beside its observation; acting (ε-greedy,
a' for SARSA) takes allowed moves only, and each transition stores the mask of s' for
Q-learning's target; demonstrations record the env's mask of s' with each transition
(``Transitions.next_masks``). Off, nothing of this runs.

Demonstrations: with ``--demos K`` each run generates its own K successful scripted
episodes (``baselines.agents.demos.generate_demos``, seeded from the run seed), as the
authors' runs each collected their own; ``--demos-file F`` loads one file and prefills
every run with the same transitions.

Beyond the paper's loop (``LearnerConfig``; each runs only when its option is not the
default, so the defaults are the loop above, bit for bit):

* ``envs_per_run`` E: each run plays E envs at once, sharing its network and replay.
  The vector env has R·E·k sub-envs, sub-env (r·E + e)·k + i being bulldozer i of env e
  of run r; the trainer's per-bulldozer arrays are (R, E·k), column e·k + i. Acting is
  one forward pass per run over its E·k observations; the run's stream draws env by
  env, bulldozer by bulldozer, and every env's transitions go into the run's replay in
  that order. An episode that ends in any of a run's envs is one of the run's episodes
  (logged in order of ending, several on one step by env index) and counts against its
  ``episodes``; a run stops acting as soon as it has logged them all, and the episodes
  its other envs are still playing are dropped, not logged (their steps so far are in
  its replay and its ``env_steps``, which counts the run's env steps over all its
  envs). Env e of run r is seeded from its own stream (e = 0: the run's one of old).
* ``max_env_steps`` (optional): a second budget, in env steps, as other libraries count
  training (``total_timesteps``, ``max_n_frames``). A run plays while it has logged fewer
  than ``episodes`` episodes and taken fewer than ``max_env_steps`` env steps; on the step
  that reaches the limit the episodes that end are logged and those still playing are
  dropped, as above (so a run takes ⌈max_env_steps / E⌉·E steps at most).
* ``replay_ratio`` ρ and ``learning_starts`` L: a run due ⌊t·ρ⌋ minibatch updates by
  its env step t gets ⌊t'·ρ⌋ − ⌊t·ρ⌋ of them on an iteration that takes it from t to
  t' = t + E (the fraction carried over), each on its own minibatch; it updates only
  once it has made L env steps (and its buffer holds more than a batch); updates due
  before then are not made up.
* ``epsilon_schedule="linear-steps"``: a run's actions use ε(t), t its env steps so far
  (:meth:`LearnerConfig.epsilon`); its E envs act on one iteration with the same t.
* ``target_update`` in steps: a run's target is refreshed when its env steps cross a
  multiple of ``target_update`` (at E = 1: every ``target_update`` steps); in episodes,
  likewise when its episode count crosses one.
* ``n_step`` n > 1: transitions go into the replay as n-step ones, built by one queue
  per (run, env, bulldozer) (VDN: per (run, env), joint) in
  :mod:`baselines.learning.nstep`; demonstrations are converted the same way first.

Seeds: run seed s is expanded into independent sub-streams, one per :class:`Stream`
(its environment, its exploration and sampling, its initial weights, its
demonstrations), each ``derive_seed([s, tag])``.

Processes, checkpoints and the run folder: :mod:`baselines.runs`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import torch
from gymnasium.spaces import Discrete
from gymnasium.vector import AutoresetMode

from baselines.agents.demos import generate_demos
from baselines.agents.rollout import RunningEpisodes, team_reward
from baselines.learning.config import LearnerConfig, mixer_problem
from baselines.learning.learner import StackedLearner
from baselines.learning.masks import allowed_moves
from baselines.learning.nstep import (NStepBatch, NStepQueues, demo_sequences,
                                      joint_demo_sequences, nstep_demos)
from baselines.learning.replay import Batch, RunStreams, StackedReplay
from ffire_marl.config import FireConfig
from ffire_marl.core import N_ACTIONS
from ffire_marl.rng import derive_seed
from ffire_marl.vector_env import ForestFireVectorEnv


class Stream(IntEnum):
    """The sub-streams of a run seed (the baseline's runs use their own)."""

    ENV = 1
    AGENT = 2
    INIT = 3
    DEMOS = 4
    BASELINE = 5
    EVAL = 6  # the benchmark's greedy episodes (the same env seeds for every learner)


def stream_words(seed: int, stream: Stream) -> list[int]:
    """The entropy of sub-stream ``stream`` of run seed ``seed`` (any int)."""
    return [int(seed) & (2**63 - 1), int(stream)]


def stream_seed(seed: int, stream: Stream) -> int:
    """A 63-bit seed for sub-stream ``stream`` of run seed ``seed``."""
    return derive_seed(stream_words(seed, stream), bits=63)


class TrainerError(ValueError):
    """A trainer that cannot be built (bad seeds, an env it cannot train on) or a state
    that does not fit it."""


class Trainer:
    """R stacked runs of one learner configuration; see the module docstring."""

    def __init__(self, fire: FireConfig, learner: LearnerConfig, seeds: list[int], episodes: int,
                 demos=None, env=None, demo_policy: str | None = None,
                 max_env_steps: int | None = None):
        """``demos``: None, an int (episodes generated per run, by ``demo_policy``:
        ``"clockwise"`` or ``"team"``, None for the default of
        :func:`~baselines.agents.demos.default_policy`), or a Transitions object
        (the same transitions prefilled into every run). ``env``: the vector env to train
        on (default: a :class:`ForestFireVectorEnv` of ``fire`` with ``envs_per_run``
        fires per run); see :func:`check_env` for what another env must offer.
        ``max_env_steps``: each run's limit in env steps (module docstring; None: none)."""
        self.fire, self.lcfg = fire, learner
        self.seeds = [int(s) for s in seeds]
        self.R = R = len(self.seeds)
        if R < 1:
            raise TrainerError("at least one seed is needed")
        self.E = E = learner.envs_per_run
        self.episodes = int(episodes)
        if max_env_steps is not None and (int(max_env_steps) != max_env_steps or max_env_steps < 1):
            raise TrainerError(f"max_env_steps must be a positive integer, got {max_env_steps!r}")
        self.max_env_steps = None if max_env_steps is None else int(max_env_steps)
        self.env = env if env is not None else ForestFireVectorEnv(
            R * E, config=fire, autoreset_mode="Disabled")
        self.k = k = check_env(self.env, R, E)
        self.W = W = E * k  # the per-bulldozer columns of a run: bulldozer i of env e at e·k + i
        problem = mixer_problem(learner, k, fire.reward_sharing)
        if problem:
            raise TrainerError(problem)
        wide = [n for n in fire.plane_names if fire.plane_high(n) > 1]
        if wide:  # the replay bit-packs observations: a 0..100 plane would become 0/1
            raise TrainerError(f"observation plane(s) {wide} are not binary; the learners' "
                               "replay stores binary planes only")
        self.obs_shape = tuple(fire.observation_shape)
        self.D = int(np.prod(self.obs_shape))
        self.sarsa = learner.target_rule == "sarsa"
        self.vdn = learner.mixer == "vdn"
        self.masked = learner.action_mask
        agents = k if self.vdn else 1  # VDN: joint transitions of the k bulldozers

        self.learner = StackedLearner(learner, R, self.D,
                                      init_seeds=[stream_words(s, Stream.INIT) for s in self.seeds],
                                      n_planes=self.obs_shape[0])
        self.replay = StackedReplay(R, self.D, learner.replay_capacity, learner.replay_mode,
                                    agents=agents, masks=self.masked, **self._nstep_kwargs())
        self.streams = RunStreams([stream_words(s, Stream.AGENT) for s in self.seeds])
        self.batch = Batch(R, learner.batch_size, self.D, agents=agents, masks=self.masked,
                           **self._nstep_kwargs(), **self._demo_flag_kwargs())
        # n-step: one queue per (run, env, bulldozer), VDN per (run, env)
        self.nstep = None if learner.n_step == 1 else NStepQueues(
            R, E if self.vdn else W, learner.n_step, learner.gamma,
            self.obs_shape, agents=agents, masks=self.masked)
        self._prefill(demos, demo_policy)

        self.iteration = 0
        self.episodes_done = np.zeros(R, np.int64)
        self.env_steps = np.zeros(R, np.int64)
        self.episode = RunningEpisodes(R * E)  # env e of run r at r·E + e
        self.act = np.zeros((R, W), np.int64)
        self.alive = np.ones((R, W), np.bool_)
        self.started = False
        self.updates = 0
        self._obs = np.zeros((R, W, *self.obs_shape), np.int8)
        self._a2 = np.zeros((R, W), np.int64)
        self._x = torch.zeros(R, W, self.D)
        self._mask = np.ones((R, W, N_ACTIONS), np.bool_)  # the action masks of _obs

    def _nstep_kwargs(self) -> dict:
        """The replay's and batch's n-step option (none at n = 1: as they always were)."""
        n = self.lcfg.n_step
        return {} if n == 1 else dict(n_step=n)

    def _demo_flag_kwargs(self) -> dict:
        """The batch's demonstration flags, which DQfD's margin loss needs (off: none)."""
        return {} if self.lcfg.demo_margin_weight == 0 else dict(demo_flags=True)

    def _prefill(self, demos, policy: str | None) -> None:
        self.demo_transitions = np.zeros(self.R, np.int64)
        if demos is None or (isinstance(demos, (int, np.integer)) and demos == 0):
            return
        if isinstance(demos, (int, np.integer)):
            for r, s in enumerate(self.seeds):
                tr = generate_demos(self.fire, int(demos), seed=stream_seed(s, Stream.DEMOS),
                                    policy=policy)
                self._prefill_run(r, tr)
        else:
            for r in range(self.R):
                self._prefill_run(r, demos)

    def _prefill_run(self, r: int, tr) -> None:
        """Prefill run r with demonstrations ``tr``; ``demo_transitions[r]`` counts what
        its replay got (VDN: joint transitions, one per env step); n-step ones with
        n > 1 (:func:`~baselines.learning.nstep.nstep_demos`, one per one-step one)."""
        n, gamma = self.lcfg.n_step, self.lcfg.gamma
        if self.vdn:
            j = joint_demos(tr, self.k)
            boot = {}
            if n > 1:
                j, steps = nstep_demos(j, joint_demo_sequences(tr.episode_steps), n, gamma)
                boot = dict(boot_steps=steps)
            self.replay.prefill(r, j.obs, j.actions, j.rewards, j.next_obs, j.next_actions,
                                j.dones, j.alive, j.alive2, next_masks=self._demo_masks(j),
                                **boot)
            self.demo_transitions[r] = len(j.actions)
            return
        boot = {}
        if n > 1:
            tr, steps = nstep_demos(tr, demo_sequences(tr), n, gamma)
            boot = dict(boot_steps=steps)
        self.replay.prefill(r, tr.obs, tr.actions, tr.rewards, tr.next_obs, tr.next_actions,
                            tr.dones, next_masks=self._demo_masks(tr), **boot)
        self.demo_transitions[r] = len(tr.actions)

    def _demo_masks(self, tr) -> np.ndarray | None:
        """The env's s' action masks of demonstrations (a masked run's only)."""
        if not self.masked:
            return None
        if tr.next_masks is None:
            raise TrainerError("action_mask=True needs demonstrations that recorded the "
                               "env's action masks; these were written before masked "
                               "learners (regenerate them with `ffire demos`)")
        return tr.next_masks

    def _info_masks(self, info: dict) -> np.ndarray | None:
        """The env's action masks (R, W, A) bool from ``info`` (a masked run's only)."""
        if not self.masked:
            return None
        if "action_mask" not in info:
            raise TrainerError("action_mask=True needs the env's info['action_mask']; "
                               f"{type(self.env).__name__} gives none")
        return np.asarray(info["action_mask"]).astype(np.bool_).reshape(self._mask.shape)

    def _by_env(self, a: np.ndarray) -> np.ndarray:
        """A per-bulldozer array (R, W, ...) viewed per env, (R, E, k, ...)."""
        return a.reshape(self.R, self.E, self.k, *a.shape[2:])

    # -- acting ----------------------------------------------------------------------------
    def epsilon(self) -> np.ndarray:
        """(R,) the ε each run acts with now: of its episode count, or (``linear-steps``)
        of its env steps so far."""
        cfg = self.lcfg
        return cfg.epsilon(self.env_steps if cfg.epsilon_per_step else self.episodes_done)

    def _select(self, obs: np.ndarray, mask: np.ndarray, out: np.ndarray,
                action_masks: np.ndarray | None = None) -> np.ndarray:
        """ε-greedy actions of the bulldozers in ``mask`` (R, W) for observations ``obs``
        (R, W, *obs): one forward pass, then each run's stream draws column by column
        (env by env, bulldozer by bulldozer); with ``action_masks`` (R, W, A), among the
        allowed moves only."""
        self._x.copy_(torch.from_numpy(obs.reshape(self.R, self.W, self.D)))
        allowed = None if action_masks is None else allowed_moves(action_masks)
        greedy = self.learner.greedy(self._x, None if allowed is None
                                     else torch.from_numpy(allowed))
        eps = self.epsilon()
        for i in range(self.W):
            col = np.ascontiguousarray(out[:, i])
            self.streams.eps_greedy(np.ascontiguousarray(greedy[:, i]), eps,
                                    np.ascontiguousarray(mask[:, i]), col, N_ACTIONS,
                                    None if allowed is None else allowed[:, i])
            out[:, i] = col
        return out

    @property
    def _masks_now(self) -> np.ndarray | None:
        """The action masks of the current observations (None: unmasked)."""
        return self._mask if self.masked else None

    def start(self) -> None:
        obs, info = self.env.reset(seed=[env_seed(s, e) for s in self.seeds
                                         for e in range(self.E)])
        self._obs[:] = obs.reshape(self._obs.shape)
        if self.masked:
            self._mask[:] = self._info_masks(info)
        self._select(self._obs, self.active[:, None] & self.alive, self.act, self._masks_now)
        self.started = True

    @property
    def active(self) -> np.ndarray:
        return playing(self.episodes_done, self.env_steps, self.episodes, self.max_env_steps)

    @property
    def finished(self) -> bool:
        return not self.active.any()

    def step(self) -> list[tuple[int, int, float, int, bool, bool]]:
        """One environment step of every playing run (E env steps each); returns the
        episodes that ended as (run, episode, return, length, died, contained)."""
        if not self.started:
            self.start()
        active = self.active
        acting = active[:, None] & self.alive  # (R, W): bulldozers whose step is a transition
        out = self._env_step()
        self.episode.add(np.repeat(active, self.E), out.team_reward.reshape(-1),
                         self._by_env(out.died).any(axis=2).reshape(-1))
        steps_before = self.env_steps.copy()
        self.env_steps[active] += self.E
        a2 = self._a2
        a2[:] = 0
        if self.sarsa:  # a' is chosen now (before this step's update), as the authors did
            self._select(out.next_obs, acting & ~out.final, a2, out.next_masks)
        self._store(active, acting, out, a2)
        self._train(active, steps_before)
        ended = self._end_episodes(active, out)
        self.iteration += 1
        return ended

    def _store(self, active: np.ndarray, acting: np.ndarray, out: "EnvStep",
               a2: np.ndarray) -> None:
        """This step's transitions, env by env: one per acting bulldozer, bulldozer by
        bulldozer; VDN: one joint transition per playing run, with the team reward
        (every bulldozer alive at the start of the step gets it under
        reward_sharing="team": the first one's is taken), the team's done (terminated)
        and the alive masks before (``acting``) and after (those still playing: alive,
        the episode not over). With n > 1 they go through the n-step queues."""
        k, nm = self.k, out.next_masks
        if self.vdn:
            for e in range(self.E):
                c = slice(e * k, (e + 1) * k)
                reward = out.rewards[:, c][np.arange(self.R), acting[:, c].argmax(axis=1)]
                step = (self._obs[:, c], self.act[:, c], reward, out.next_obs[:, c], a2[:, c])
                alive, alive2 = acting[:, c], acting[:, c] & ~out.final[:, c]
                masks = None if nm is None else nm[:, c]
                if self.nstep is None:
                    self.replay.add(active, *step, out.terminated[:, e], alive, alive2,
                                    next_masks=masks)
                    continue
                self._add_nstep(self.nstep.push(e, active, *step, out.terminated[:, e],
                                                out.done[:, e], alive, alive2, masks))
            return
        for w in range(self.W):
            step = (self._obs[:, w], self.act[:, w], out.rewards[:, w], out.next_obs[:, w],
                    a2[:, w])
            masks = None if nm is None else nm[:, w]
            if self.nstep is None:
                self.replay.add(acting[:, w], *step, out.final[:, w], next_masks=masks)
                continue
            ended = out.final[:, w] | out.done[:, w // k]
            self._add_nstep(self.nstep.push(w, acting[:, w], *step, out.final[:, w], ended,
                                            next_masks=masks))

    def _add_nstep(self, batches: list[NStepBatch]) -> None:
        for b in batches:
            joint = {} if b.alive is None else dict(alive=b.alive, alive2=b.alive2)
            self.replay.add(b.mask, b.obs, b.actions, b.rewards, b.next_obs, b.next_actions,
                            b.dones, **joint, next_masks=b.next_masks, boot_steps=b.boot_steps)

    def _env_step(self) -> "EnvStep":
        R, E, k = self.R, self.E, self.k
        obs, rew, term, trunc, info = self.env.step(self.act.reshape(-1))
        shape = self.act.shape  # (R, W)
        died = np.asarray(info["died"], np.bool_).reshape(shape)
        alive = (np.asarray(info["alive"], np.bool_).reshape(shape) if "alive" in info
                 else ~died)  # a one-bulldozer env without the key: alive until it dies
        rew = np.asarray(rew, np.float64).reshape(shape)
        terminated = np.asarray(term, np.bool_).reshape(R, E, k)[:, :, 0]
        truncated = np.asarray(trunc, np.bool_).reshape(R, E, k)[:, :, 0]
        contained = np.asarray(info.get("contained", np.zeros(R * E * k)),
                               np.bool_).reshape(R, E, k)[:, :, 0]
        team = team_reward(rew.reshape(R * E, k), self.alive.reshape(R * E, k)).reshape(R, E)
        return EnvStep(next_obs=obs.reshape(self._obs.shape), rewards=rew.astype(np.float32),
                       team_reward=team, died=died, alive=alive,
                       final=died | np.repeat(terminated, k, axis=1),
                       terminated=terminated, done=terminated | truncated, contained=contained,
                       next_masks=self._info_masks(info))

    def _train(self, active: np.ndarray, steps_before: np.ndarray) -> None:
        """The minibatch updates this step's env steps are due (module docstring), then
        the target refreshes."""
        cfg = self.lcfg
        due = (np.floor(self.env_steps * cfg.replay_ratio).astype(np.int64)
               - np.floor(steps_before * cfg.replay_ratio).astype(np.int64))
        ready = (active & (self.replay.sizes() > cfg.batch_size)
                 & (self.env_steps >= cfg.learning_starts))
        for u in range(int(due.max(initial=0))):
            train = ready & (due > u)
            if not train.any():
                break
            self.replay.sample_into(self.streams, train, self.batch)
            self.learner.update(self.batch, train)
            self.updates += int(train.sum())
        if cfg.target_update_unit == "steps":
            tu = cfg.target_update
            refresh = active & (self.env_steps // tu > steps_before // tu)
            if refresh.any():
                self.learner.refresh_target(refresh)

    def _end_episodes(self, active: np.ndarray, out: "EnvStep") -> list[tuple]:
        """Log the episodes that ended, reset the envs whose episode ended, and choose
        every playing bulldozer's next action."""
        ended = self._log_episodes(active, out)
        self._obs, self.alive = out.next_obs.copy(), out.alive.copy()
        if self.masked:
            self._mask[:] = out.next_masks
        if self.nstep is not None:  # a finished run's envs play on unrecorded
            self.nstep.clear(~self.active)
        # every ended episode is reset, a finished run's too: a vector env without
        # autoreset must not step a finished sub-env (a finished run's play is not stored)
        if out.done.any():
            obs, info = self.env.reset(options={"reset_mask": out.done.reshape(-1).copy()})
            self._by_env(self._obs)[out.done] = self._by_env(obs.reshape(self._obs.shape))[out.done]
            if self.masked:
                self._by_env(self._mask)[out.done] = self._by_env(self._info_masks(info))[out.done]
            self._by_env(self.alive)[out.done] = True
        reset = np.repeat(out.done & self.active[:, None], self.k, axis=1)  # (R, W)
        playing = self.active[:, None] & self.alive
        if self.sarsa:
            self.act[:] = self._a2
            if reset.any():
                self._select(self._obs, reset & self.alive, self.act, self._masks_now)
        else:
            self._select(self._obs, playing, self.act, self._masks_now)
        return ended

    def _log_episodes(self, active: np.ndarray, out: "EnvStep") -> list[tuple]:
        """The episodes that ended on this step in the playing runs' envs, env by env,
        each counted against its run's budget (those past it are dropped), and the
        per-episode target refreshes."""
        cfg = self.lcfg
        ended, before = [], self.episodes_done.copy()
        for r in np.flatnonzero(active & out.done.any(axis=1)):
            for e in np.flatnonzero(out.done[r]):
                f = r * self.E + e
                if self.episodes_done[r] < self.episodes:
                    ended.append((int(r), int(self.episodes_done[r]), float(self.episode.ret[f]),
                                  int(self.episode.length[f]), bool(self.episode.died[f]),
                                  bool(out.contained[r, e])))
                    self.episodes_done[r] += 1
                self.episode.clear(f)
        finished = active & ~self.active
        if finished.any():  # the episodes still playing are dropped
            self.episode.clear(np.repeat(finished, self.E))
        if ended and cfg.target_update_unit == "episodes":
            tu = cfg.target_update
            refresh = self.episodes_done // tu > before // tu
            if refresh.any():
                self.learner.refresh_target(refresh)
        return ended

    # -- state -----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        if not hasattr(self.env, "state_dict"):
            raise TrainerError(f"{type(self.env).__name__} has no state_dict(): a run on it "
                               "cannot be checkpointed")
        extra = dict(action_masks=self._mask.copy()) if self.masked else {}
        if self.E > 1:  # (states of one env per run stay as they were)
            extra["envs_per_run"] = self.E
        if self.nstep is not None:
            extra["nstep"] = self.nstep.state_dict()
        if self.max_env_steps is not None:
            extra["max_env_steps"] = self.max_env_steps
        return dict(
            **extra,
            seeds=list(self.seeds), episodes=self.episodes, iteration=self.iteration,
            started=self.started, updates=self.updates,
            episodes_done=self.episodes_done.copy(), env_steps=self.env_steps.copy(),
            ep_return=self.episode.ret.copy(), ep_len=self.episode.length.copy(),
            ep_died=self.episode.died.copy(), act=self.act.reshape(-1).copy(),
            alive=self.alive.copy(), obs=self._obs.copy(),
            demo_transitions=self.demo_transitions.copy(),
            learner=self.learner.state_dict(), replay=self.replay.state_dict(),
            streams=self.streams.state.copy(),
            env=self.env.state_dict(),
        )

    def load_state_dict(self, d: dict) -> None:
        if list(d["seeds"]) != self.seeds or int(d["episodes"]) != self.episodes:
            raise TrainerError("the state was saved for other seeds or episode count")
        if d.get("max_env_steps") != self.max_env_steps:
            raise TrainerError(f"the state was saved with max_env_steps={d.get('max_env_steps')}, "
                               f"this trainer has {self.max_env_steps}")
        if int(d.get("envs_per_run", 1)) != self.E:
            raise TrainerError(f"the state was saved with {int(d.get('envs_per_run', 1))} "
                               f"env(s) per run, this trainer plays {self.E}")
        if np.shape(d["obs"]) != self._obs.shape:
            raise TrainerError(f"the state was saved for observations of shape "
                               f"{np.shape(d['obs'])}, this trainer's are {self._obs.shape} "
                               "(another grid, planes or number of bulldozers)")
        if (self.nstep is not None) != ("nstep" in d):
            raise TrainerError("the state was saved " + ("without" if self.nstep else "with")
                               + " n-step queues, this trainer has "
                               + (f"n_step={self.lcfg.n_step}" if self.nstep else "none"))
        try:  # first: nothing is restored from a state of another replay or network
            self.replay.check_state(d["replay"])  # another mixer, capacity, ...
            self.learner.load_state_dict(d["learner"])  # a CNN checkpoint as an MLP, ...
            if self.nstep is not None:
                self.nstep.load_state_dict(d["nstep"])
        except ValueError as e:
            raise TrainerError(str(e)) from None
        self.iteration = int(d["iteration"])
        self.started = bool(d["started"])
        self.updates = int(d["updates"])
        for k in ("episodes_done", "env_steps", "demo_transitions"):
            getattr(self, k)[:] = d[k]
        self.act[:] = np.asarray(d["act"]).reshape(self.act.shape)
        self.alive[:] = d.get("alive", True)  # states before k > 1: alive within an episode
        self.episode.ret[:], self.episode.length[:], self.episode.died[:] = (
            d["ep_return"], d["ep_len"], d["ep_died"])
        self._obs[:] = d["obs"]
        if self.masked:
            self._mask[:] = d["action_masks"]
        self.replay.load_state_dict(d["replay"])
        self.streams.state[:] = d["streams"]
        try:  # states before the vector env held the core's state alone
            self.env.load_state_dict(d["env"] if "env" in d else {"core": d["core"]})
        except ValueError as e:
            raise TrainerError(str(e)) from None


def playing(episodes_done, env_steps, episodes: int, max_env_steps: int | None) -> np.ndarray:
    """Which runs still play: those below both budgets (module docstring)."""
    out = np.asarray(episodes_done) < episodes
    if max_env_steps is not None:
        out &= np.asarray(env_steps) < max_env_steps
    return out


def env_seed(seed: int, env: int) -> int:
    """The reset seed of env ``env`` of run seed ``seed``: env 0's is the run's
    :data:`Stream.ENV` seed (a run of one env is seeded as it always was), env e > 0's
    its own stream derived from it."""
    if env == 0:
        return stream_seed(seed, Stream.ENV)
    return derive_seed(stream_words(seed, Stream.ENV) + [int(env)], bits=63)


@dataclass
class EnvStep:
    """One step of the vector env, shaped (R, W) per bulldozer (column e·k + i) and
    (R, E) per env."""

    next_obs: np.ndarray     # (R, W, *obs)
    rewards: np.ndarray      # (R, W) float32, each bulldozer's
    team_reward: np.ndarray  # (R, E) the team's reward (rollout.team_reward): the return's step
    died: np.ndarray         # (R, W) entered fire on this step
    alive: np.ndarray        # (R, W) alive after it
    final: np.ndarray        # (R, W) this bulldozer's last transition: it died or the episode terminated
    terminated: np.ndarray   # (R, E) the episode terminated (fire out or every bulldozer dead)
    done: np.ndarray         # (R, E) the episode ended (terminated or truncated)
    contained: np.ndarray    # (R, E) the containment reward has been paid
    next_masks: np.ndarray | None = None  # (R, W, A) bool: next_obs's action masks (masked)


def check_env(env, n_runs: int, envs_per_run: int = 1) -> int:
    """The bulldozers per env of ``env``, after checking that it can host ``n_runs`` runs
    of ``envs_per_run`` E envs: a Gymnasium vector env with ``n_runs * E * k`` sub-envs
    (``k = env.n_agents``, 1 when absent; sub-env ``(r * E + e) * k + i`` is bulldozer i
    of env e of run r), ``Discrete(4)`` actions, autoreset ``Disabled`` (an env is reset
    only when its episode has ended: ``reset(options={"reset_mask": (n_runs * E,)
    bool})``) and ``info["died"]``."""
    k = int(getattr(env, "n_agents", 1))
    E = int(envs_per_run)
    if env.num_envs != n_runs * E * k:
        envs = f"{n_runs} runs" if E == 1 else f"{n_runs} runs of {E} envs"
        raise TrainerError(f"the env has {env.num_envs} sub-envs; {envs} of {k} "
                           f"bulldozer(s) need {n_runs * E * k}")
    mode = getattr(env, "autoreset_mode", env.metadata.get("autoreset_mode"))
    if mode is not AutoresetMode.DISABLED:
        raise TrainerError(f"the env's autoreset mode is {mode}; the trainer resets runs "
                           "itself and needs AutoresetMode.DISABLED")
    space = env.single_action_space
    if not isinstance(space, Discrete) or space.n != N_ACTIONS:
        raise TrainerError(f"the env's single action space is {space}; the learners need "
                           f"Discrete({N_ACTIONS})")
    return k


@dataclass
class JointDemos:
    """Demonstrations as S joint transitions of k bulldozers (one per env step)."""

    obs: np.ndarray           # (S, k, C, N, N); zeros for a bulldozer dead before the step
    actions: np.ndarray       # (S, k) int64
    rewards: np.ndarray       # (S,) float32, the team's
    next_obs: np.ndarray      # (S, k, C, N, N)
    next_actions: np.ndarray  # (S, k) int64
    dones: np.ndarray         # (S,) bool: every bulldozer of the step died on it
    alive: np.ndarray         # (S, k) bool: the bulldozers whose step it is
    alive2: np.ndarray        # (S, k) bool: those of them that did not die on it
    next_masks: np.ndarray | None = None  # (S, k, 4) bool: the env's masks at s' (if kept)


def joint_demos(tr, k: int) -> JointDemos:
    """Per-bulldozer demonstrations ``tr`` (``baselines.agents.demos.Transitions``)
    regrouped into joint transitions for VDN.

    A step's rows are a run of increasing ``agents`` within an episode, so a step starts
    at each episode's first row and wherever the bulldozer index does not increase (the
    set of living bulldozers only shrinks). The team reward is the step's first row's
    (ValueError unless every row of the step has it, as under reward_sharing="team").
    """
    agents = np.asarray(tr.agents, np.int64)
    T = len(agents)
    if T and (agents.min() < 0 or agents.max() >= k):
        raise ValueError(f"demonstrations name bulldozers {agents.min()}..{agents.max()}; "
                         f"this run has {k}")
    start = np.ones(T, np.bool_)
    start[1:] = agents[1:] <= agents[:-1]
    start[np.cumsum(tr.episode_lengths)[:-1]] = True  # each episode's first row
    step = np.cumsum(start) - 1
    S = int(step[-1]) + 1 if T else 0
    if S != int(np.sum(tr.episode_steps)):
        raise ValueError(f"demonstrations of {int(np.sum(tr.episode_steps))} env steps "
                         f"regroup into {S}: their rows are not step by step, bulldozer "
                         "by bulldozer")
    rewards = np.asarray(tr.rewards, np.float32)
    firsts = np.flatnonzero(start)
    if T and not np.array_equal(rewards, rewards[firsts][step]):
        raise ValueError("the bulldozers of a demonstration step got different rewards: VDN "
                         "needs the team reward (reward_sharing='team')")
    place = functools.partial(_scatter, (S, k), step, agents)
    alive = place(np.ones(T, np.bool_))
    alive2 = alive & ~place(np.asarray(tr.dones, np.bool_))
    return JointDemos(obs=place(tr.obs), actions=place(np.asarray(tr.actions, np.int64)),
                      rewards=rewards[firsts], next_obs=place(tr.next_obs),
                      next_actions=place(np.asarray(tr.next_actions, np.int64)),
                      dones=~alive2.any(axis=1), alive=alive, alive2=alive2,
                      next_masks=None if tr.next_masks is None else place(tr.next_masks))


def _scatter(lead: tuple, step: np.ndarray, agents: np.ndarray, values) -> np.ndarray:
    """An array of shape ``lead + values.shape[1:]``, zero but for ``values[t]`` at
    ``[step[t], agents[t]]``."""
    values = np.asarray(values)
    out = np.zeros(tuple(lead) + values.shape[1:], values.dtype)
    out[step, agents] = values
    return out
