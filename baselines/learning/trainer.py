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
                 demos=None, env=None, demo_policy: str | None = None):
        """``demos``: None, an int (episodes generated per run, by ``demo_policy``:
        ``"clockwise"`` or ``"team"``, None for the default of
        :func:`~baselines.agents.demos.default_policy`), or a Transitions object
        (the same transitions prefilled into every run). ``env``: the vector env to train
        on (default: a :class:`ForestFireVectorEnv` of ``fire`` with one fire per run); see
        :func:`check_env` for what another env must offer."""
        self.fire, self.lcfg = fire, learner
        self.seeds = [int(s) for s in seeds]
        self.R = R = len(self.seeds)
        if R < 1:
            raise TrainerError("at least one seed is needed")
        self.episodes = int(episodes)
        self.env = env if env is not None else ForestFireVectorEnv(
            R, config=fire, autoreset_mode="Disabled")
        self.k = k = check_env(self.env, R)
        problem = mixer_problem(learner, k, fire.reward_sharing)
        if problem:
            raise TrainerError(problem)
        wide = [n for n in fire.plane_names if fire.plane_high(n) > 1]
        if wide:  # the replay bit-packs observations: a 0..100 plane would become 0/1
            raise TrainerError(f"observation plane(s) {wide} are not binary; the learners' "
                               "replay stores binary planes only")
        N, C = fire.grid_size, fire.n_planes
        self.D = C * N * N
        self.sarsa = learner.target_rule == "sarsa"
        self.vdn = learner.mixer == "vdn"
        self.masked = learner.action_mask
        agents = k if self.vdn else 1  # VDN: joint transitions of the k bulldozers

        self.learner = StackedLearner(learner, R, self.D,
                                      init_seeds=[stream_words(s, Stream.INIT) for s in self.seeds],
                                      n_planes=C)
        self.replay = StackedReplay(R, self.D, learner.replay_capacity, learner.replay_mode,
                                    agents=agents, masks=self.masked)
        self.streams = RunStreams([stream_words(s, Stream.AGENT) for s in self.seeds])
        self.batch = Batch(R, learner.batch_size, self.D, agents=agents, masks=self.masked)
        self._prefill(demos, demo_policy)

        self.iteration = 0
        self.episodes_done = np.zeros(R, np.int64)
        self.env_steps = np.zeros(R, np.int64)
        self.episode = RunningEpisodes(R)
        self.act = np.zeros((R, k), np.int64)
        self.alive = np.ones((R, k), np.bool_)
        self.started = False
        self.updates = 0
        self._obs = np.zeros((R, k, C, N, N), np.int8)
        self._a2 = np.zeros((R, k), np.int64)
        self._x = torch.zeros(R, k, self.D)
        self._mask = np.ones((R, k, N_ACTIONS), np.bool_)  # the action masks of _obs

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
        its replay got (VDN: joint transitions, one per env step)."""
        if self.vdn:
            j = joint_demos(tr, self.k)
            self.replay.prefill(r, j.obs, j.actions, j.rewards, j.next_obs, j.next_actions,
                                j.dones, j.alive, j.alive2, next_masks=self._demo_masks(j))
            self.demo_transitions[r] = len(j.actions)
            return
        self.replay.prefill(r, tr.obs, tr.actions, tr.rewards, tr.next_obs, tr.next_actions,
                            tr.dones, next_masks=self._demo_masks(tr))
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
        """The env's action masks (R, k, A) bool from ``info`` (a masked run's only)."""
        if not self.masked:
            return None
        if "action_mask" not in info:
            raise TrainerError("action_mask=True needs the env's info['action_mask']; "
                               f"{type(self.env).__name__} gives none")
        return np.asarray(info["action_mask"]).astype(np.bool_).reshape(self._mask.shape)

    # -- acting ----------------------------------------------------------------------------
    def _select(self, obs: np.ndarray, mask: np.ndarray, out: np.ndarray,
                action_masks: np.ndarray | None = None) -> np.ndarray:
        """ε-greedy actions of the bulldozers in ``mask`` (R, k) for observations ``obs``
        (R, k, C, N, N): one forward pass, then each run's stream draws bulldozer by
        bulldozer; with ``action_masks`` (R, k, A), among the allowed moves only."""
        self._x.copy_(torch.from_numpy(obs.reshape(self.R, self.k, self.D)))
        allowed = None if action_masks is None else allowed_moves(action_masks)
        greedy = self.learner.greedy(self._x, None if allowed is None
                                     else torch.from_numpy(allowed))
        eps = self.lcfg.epsilon(self.episodes_done)
        for i in range(self.k):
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
        obs, info = self.env.reset(seed=[stream_seed(s, Stream.ENV) for s in self.seeds])
        self._obs[:] = obs.reshape(self._obs.shape)
        if self.masked:
            self._mask[:] = self._info_masks(info)
        self._select(self._obs, self.active[:, None] & self.alive, self.act, self._masks_now)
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
        active = self.active
        acting = active[:, None] & self.alive  # (R, k): bulldozers whose step is a transition
        out = self._env_step()
        self.episode.add(active, out.team_reward, out.died.any(axis=1))
        self.env_steps[active] += 1
        a2 = self._a2
        a2[:] = 0
        if self.sarsa:  # a' is chosen now (before this step's update), as the authors did
            self._select(out.next_obs, acting & ~out.final, a2, out.next_masks)
        self._store(active, acting, out, a2)
        self._train(active)
        ended = self._end_episodes(active, out)
        self.iteration += 1
        return ended

    def _store(self, active: np.ndarray, acting: np.ndarray, out: "EnvStep",
               a2: np.ndarray) -> None:
        """This step's transitions: one per acting bulldozer, bulldozer by bulldozer;
        VDN: one joint transition per playing run, with the team reward (every bulldozer
        alive at the start of the step gets it under reward_sharing="team": the first
        one's is taken), the team's done (terminated) and the alive masks before
        (``acting``) and after (those still playing: alive, the episode not over)."""
        if self.vdn:
            reward = out.rewards[np.arange(self.R), acting.argmax(axis=1)]
            self.replay.add(active, self._obs, self.act, reward, out.next_obs, a2,
                            out.terminated, acting, acting & ~out.final,
                            next_masks=out.next_masks)
            return
        for i in range(self.k):
            self.replay.add(acting[:, i], self._obs[:, i], self.act[:, i], out.rewards[:, i],
                            out.next_obs[:, i], a2[:, i], out.final[:, i],
                            next_masks=None if out.next_masks is None else out.next_masks[:, i])

    def _env_step(self) -> "EnvStep":
        R, k = self.R, self.k
        obs, rew, term, trunc, info = self.env.step(self.act.reshape(R * k))
        died = np.asarray(info["died"], np.bool_).reshape(R, k)
        alive = (np.asarray(info["alive"], np.bool_).reshape(R, k) if "alive" in info
                 else ~died)  # a one-bulldozer env without the key: alive until it dies
        rew = np.asarray(rew, np.float64).reshape(R, k)
        terminated = np.asarray(term, np.bool_).reshape(R, k)[:, 0]
        truncated = np.asarray(trunc, np.bool_).reshape(R, k)[:, 0]
        contained = np.asarray(info.get("contained", np.zeros(R * k)), np.bool_).reshape(R, k)[:, 0]
        return EnvStep(next_obs=obs.reshape(self._obs.shape), rewards=rew.astype(np.float32),
                       team_reward=team_reward(rew, self.alive),
                       died=died, alive=alive, final=died | terminated[:, None],
                       terminated=terminated, done=terminated | truncated, contained=contained,
                       next_masks=self._info_masks(info))

    def _train(self, active: np.ndarray) -> None:
        cfg = self.lcfg
        train = active & (self.replay.sizes() > cfg.batch_size)
        if train.any():
            self.replay.sample_into(self.streams, train, self.batch)
            self.learner.update(self.batch, train)
            self.updates += int(train.sum())
        if cfg.target_update_unit == "steps":
            refresh = active & (self.env_steps % cfg.target_update == 0)
            if refresh.any():
                self.learner.refresh_target(refresh)

    def _end_episodes(self, active: np.ndarray, out: "EnvStep") -> list[tuple]:
        """Log the episodes that ended, reset the runs that have episodes left, and
        choose every playing bulldozer's next action."""
        cfg = self.lcfg
        ended_runs = np.flatnonzero(active & out.done)
        ended = [(int(r), int(self.episodes_done[r]), float(self.episode.ret[r]),
                  int(self.episode.length[r]), bool(self.episode.died[r]), bool(out.contained[r]))
                 for r in ended_runs]
        self._obs, self.alive = out.next_obs.copy(), out.alive.copy()
        if self.masked:
            self._mask[:] = out.next_masks
        if len(ended_runs):
            self.episodes_done[ended_runs] += 1
            self.episode.clear(ended_runs)
            if cfg.target_update_unit == "episodes":
                refresh = np.zeros(self.R, np.bool_)
                refresh[ended_runs] = self.episodes_done[ended_runs] % cfg.target_update == 0
                if refresh.any():
                    self.learner.refresh_target(refresh)
        # every ended episode is reset, a finished run's too: a vector env without
        # autoreset must not step a finished sub-env (a finished run's play is not stored)
        if out.done.any():
            obs, info = self.env.reset(options={"reset_mask": out.done.copy()})
            self._obs[out.done] = obs.reshape(self._obs.shape)[out.done]
            if self.masked:
                self._mask[out.done] = self._info_masks(info)[out.done]
            self.alive[out.done] = True
        reset = out.done & self.active
        playing = self.active[:, None] & self.alive
        if self.sarsa:
            self.act[:] = self._a2
            if reset.any():
                self._select(self._obs, reset[:, None] & self.alive, self.act, self._masks_now)
        else:
            self._select(self._obs, playing, self.act, self._masks_now)
        return ended

    # -- state -----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        if not hasattr(self.env, "state_dict"):
            raise TrainerError(f"{type(self.env).__name__} has no state_dict(): a run on it "
                               "cannot be checkpointed")
        masks = dict(action_masks=self._mask.copy()) if self.masked else {}
        return dict(
            **masks,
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
        if np.shape(d["obs"]) != self._obs.shape:
            raise TrainerError(f"the state was saved for observations of shape "
                               f"{np.shape(d['obs'])}, this trainer's are {self._obs.shape} "
                               "(another grid, planes or number of bulldozers)")
        try:  # first: nothing is restored from a state of another replay or network
            self.replay.check_state(d["replay"])  # another mixer, capacity, ...
            self.learner.load_state_dict(d["learner"])  # a CNN checkpoint as an MLP, ...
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


@dataclass
class EnvStep:
    """One step of the vector env, shaped (R, k) per bulldozer and (R,) per run."""

    next_obs: np.ndarray     # (R, k, C, N, N)
    rewards: np.ndarray      # (R, k) float32, each bulldozer's
    team_reward: np.ndarray  # (R,) the team's reward (rollout.team_reward): the return's step
    died: np.ndarray         # (R, k) entered fire on this step
    alive: np.ndarray        # (R, k) alive after it
    final: np.ndarray        # (R, k) this bulldozer's last transition: it died or the episode terminated
    terminated: np.ndarray   # (R,) the episode terminated (fire out or every bulldozer dead)
    done: np.ndarray         # (R,) the episode ended (terminated or truncated)
    contained: np.ndarray    # (R,) the containment reward has been paid
    next_masks: np.ndarray | None = None  # (R, k, A) bool: next_obs's action masks (masked)


def check_env(env, n_runs: int) -> int:
    """The bulldozers per run of ``env``, after checking that it can host ``n_runs`` runs:
    a Gymnasium vector env with ``n_runs * k`` sub-envs (``k = env.n_agents``, 1 when
    absent; sub-env ``r * k + i`` is bulldozer i of run r), ``Discrete(4)`` actions,
    autoreset ``Disabled`` (a run is reset only while it has episodes to play:
    ``reset(options={"reset_mask": (n_runs,) bool})``) and ``info["died"]``."""
    k = int(getattr(env, "n_agents", 1))
    if env.num_envs != n_runs * k:
        raise TrainerError(f"the env has {env.num_envs} sub-envs; {n_runs} runs of {k} "
                           f"bulldozer(s) need {n_runs * k}")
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
