"""Demonstration episodes from a scripted policy (``docs/baselines.md``).

The demonstrator runs on a batch of environments: the clockwise scripted agent
(``policy="clockwise"``, the default for one bulldozer) or the team heuristic
(``policy="team"``, the default for k > 1). An episode is cut at the step that pays the
containment reward (``StepResult.newly_contained``) and that step's transitions are
stored as *not* terminal, so learners bootstrap from them. Only episodes that reach
containment are kept: "n demonstration episodes" means n successful ones.

Failed attempts are discarded: the fire burnt out, the step limit truncated the
episode, every bulldozer died, or (an early exit that changes nothing) the fire reached
the border so that containment has become impossible; an episode whose containment step
is also the step the fire burnt out, or the step every bulldozer died, is discarded too
(its last transitions could not honestly be stored as non-terminal). By default an
attempt also fails as soon as any bulldozer dies, so kept episodes hold no death; with
``keep_deaths=True`` an episode where the survivors contained the fire is kept (at k = 1
a death ends the episode, so the option changes nothing there).

Transitions are per bulldozer: each env step of a kept episode gives one transition per
bulldozer alive at the start of the step, in the order episode, step, bulldozer 0..k-1:
(its observation, its action, its reward as the env pays it, its next observation, its
next action, done). ``done`` is True only on a bulldozer's death step (with
``keep_deaths``), after which it has no transitions. ``next_actions`` is the action the
demonstrator takes in the next state; for the cut last step it is the action it would
take from s' (the clockwise agent decides it with the same policy and random stream,
then it is discarded; the team heuristic is deterministic and is evaluated on s').
At k = 1 this is exactly what the single-bulldozer demonstrations always were.

File format: one ``.npz`` (``np.savez_compressed``) holding the arrays of
:class:`Transitions` plus ``metadata``, a JSON string: ``format``, ``format_version``,
``config`` (``FireConfig.to_dict()``), ``seed``, ``count`` (episodes), ``transitions``,
``n_bulldozers``, ``policy`` and ``keep_deaths``. Files written before team
demonstrations lack ``agents``, ``episode_steps`` and the last three keys; they are
single-bulldozer clockwise files and load as such. Files written before masked learners
lack ``next_masks`` (the env's action mask at s', which a masked learner bootstraps
over); they load with ``next_masks=None``.
"""

from __future__ import annotations

import json
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.agents.heuristics import HEURISTICS, make_heuristic
from baselines.formats import check_header
from ffire_marl.config import FireConfig
from ffire_marl.core import N_ACTIONS, FireCore

FORMAT = "ffire_marl.demos"
FORMAT_VERSION = 1
_ARRAYS = ("obs", "actions", "rewards", "next_obs", "next_actions", "dones", "episode_lengths")
_TEAM_ARRAYS = ("agents", "episode_steps")
"""Arrays added with team demonstrations: optional in a file, derived for k = 1."""
_MASK_ARRAYS = ("next_masks",)
"""The env's action masks at s', added for masked learners: optional in a file (files
written before hold none; a masked run refuses them)."""


@dataclass
class Transitions:
    """Demonstration transitions of n episodes, T transitions in all, episode by episode,
    then step by step, then bulldozer by bulldozer (the module doc)."""

    obs: np.ndarray              # uint8 (T,) + observation_shape: the bulldozer's own observation
    actions: np.ndarray          # int64 (T,)
    rewards: np.ndarray          # float32 (T,): the bulldozer's reward as the env paid it
    next_obs: np.ndarray         # uint8 (T,) + observation_shape
    next_actions: np.ndarray     # int64 (T,)
    dones: np.ndarray            # bool (T,): the bulldozer died on this step
    episode_lengths: np.ndarray  # int64 (n,): transitions per episode, sums to T
    agents: np.ndarray | None = None         # int64 (T,): the bulldozer of each transition
    episode_steps: np.ndarray | None = None  # int64 (n,): env steps per episode
    next_masks: np.ndarray | None = None     # bool (T, 4): the env's action mask at s'
    """None in files written before masked learners (``load_demos``)."""
    policy: str = "clockwise"
    """The demonstrator (a :data:`~baselines.agents.heuristics.HEURISTICS` name)."""
    keep_deaths: bool = False
    """Whether episodes with a death were kept (else none holds one)."""
    stats: "DemoStats | None" = field(default=None, repr=False, compare=False)
    """How :func:`generate_demos` went (None for loaded files)."""

    def __post_init__(self):
        # single-bulldozer transitions need not name their bulldozer or count steps
        if self.agents is None:
            self.agents = np.zeros(len(self.actions), np.int64)
        if self.episode_steps is None:
            self.episode_steps = np.array(self.episode_lengths, np.int64, copy=True)

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def n_episodes(self) -> int:
        return len(self.episode_lengths)


@dataclass
class DemoStats:
    """How a :func:`generate_demos` call went (``Transitions.stats``)."""

    episodes: int
    transitions: int
    attempts: int
    seconds: float
    steps: int = 0
    """Env steps of the kept episodes (= transitions at k = 1)."""

    @property
    def success_rate(self) -> float:
        return self.episodes / self.attempts if self.attempts else float("nan")

    @property
    def mean_transitions(self) -> float:
        return self.transitions / self.episodes if self.episodes else float("nan")


def default_policy(config: FireConfig) -> str:
    """The demonstrator a config gets by default: clockwise for k = 1, team for k > 1."""
    return "clockwise" if config.n_bulldozers == 1 else "team"


def generate_demos(config: FireConfig, n_episodes: int, *, seed: int = 0, num_envs: int = 256,
                   max_attempts: int | None = None, policy: str | None = None,
                   keep_deaths: bool = False) -> Transitions:
    """``n_episodes`` successful demonstration episodes, cut at containment, as per-bulldozer
    transitions (module doc).

    ``policy``: ``"clockwise"`` or ``"team"`` (None: :func:`default_policy`). Env b of the
    core is seeded with ``seed + b`` and the clockwise policy with ``seed``; the result is
    deterministic for a given (config, seed, num_envs, policy, keep_deaths). The kept
    episodes are the first ``n_episodes`` successes in the order the attempts were
    *started* (attempts still running past that point are dropped), so the selection
    does not favour episodes that finish quickly. At most ``max_attempts`` episodes are
    started (default ``50 * n_episodes + 1000``); if fewer than ``n_episodes`` of them
    succeed a ``RuntimeError`` says so.
    """
    policy = default_policy(config) if policy is None else policy
    if policy not in HEURISTICS:
        raise ValueError(f"policy must be one of {tuple(HEURISTICS)}, got {policy!r}")
    n_episodes, max_attempts = _check_counts(n_episodes, max_attempts)
    t0 = time.perf_counter()
    collector = _Collector(config, int(min(num_envs, max_attempts)), seed, n_episodes,
                           max_attempts, policy, bool(keep_deaths))
    kept, attempts = collector.run()
    if len(kept) < n_episodes:
        raise RuntimeError(
            f"only {len(kept)} of {n_episodes} demonstration episodes reached containment "
            f"in {attempts} attempts (max_attempts={max_attempts}); with this config the "
            f"{policy} policy rarely or never contains the fire")
    tr = _assemble(kept, policy, bool(keep_deaths))
    tr.stats = DemoStats(episodes=n_episodes, transitions=len(tr), attempts=attempts,
                         seconds=time.perf_counter() - t0, steps=int(tr.episode_steps.sum()))
    return tr


def _check_counts(n_episodes, max_attempts) -> tuple[int, int]:
    """(n_episodes, max_attempts) as ints, the default filled in; ValueError if not > 0."""
    if not isinstance(n_episodes, (int, np.integer)) or isinstance(n_episodes, bool) or n_episodes < 1:
        raise ValueError(f"n_episodes must be a positive integer, got {n_episodes!r}")
    if max_attempts is None:
        max_attempts = 50 * int(n_episodes) + 1000
    if not isinstance(max_attempts, (int, np.integer)) or max_attempts < 1:
        raise ValueError(f"max_attempts must be a positive integer, got {max_attempts!r}")
    return int(n_episodes), int(max_attempts)


def _assemble(kept: list[tuple], policy: str, keep_deaths: bool) -> Transitions:
    """The kept episodes' (obs, actions, rewards, alive, died, masks) buffers as
    transitions."""
    parts = [_episode_transitions(*episode) for episode in kept]
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return Transitions(
        **arrays,
        episode_lengths=np.array([len(p["actions"]) for p in parts], np.int64),
        episode_steps=np.array([len(rew) for _, _, rew, *_ in kept], np.int64),
        policy=policy, keep_deaths=keep_deaths)


def _episode_transitions(obs, act, rew, alive, died, masks) -> dict:
    """One episode's transitions: n steps of obs (n + 1, k, C, N, N), actions (n + 1, k)
    (row n: the actions from the last state), rewards, alive at the step's start and died
    (n, k), the env's action masks (n + 1, k, 4). Boolean indexing by ``alive`` keeps the
    order step, then bulldozer."""
    k = alive.shape[1]
    return dict(obs=obs[:-1][alive], actions=act[:-1][alive], rewards=rew[alive],
                next_obs=obs[1:][alive], next_actions=act[1:][alive], dones=died[alive],
                next_masks=masks[1:][alive].astype(np.bool_),
                agents=np.broadcast_to(np.arange(k, dtype=np.int64), alive.shape)[alive])


class _Demonstrator:
    """The policy the demonstrations follow, and the actions it would take next."""

    def __init__(self, policy: str, config: FireConfig, seed: int):
        self.name = policy
        self.policy = make_heuristic(policy, config, seed)

    def act(self, obs: np.ndarray, core: FireCore) -> np.ndarray:
        return self.policy(obs, core)

    def next_actions(self, obs: np.ndarray, core: FireCore, idx: np.ndarray) -> np.ndarray:
        """The actions (len(idx), k) it would take in envs ``idx``. Only those envs draw
        from the clockwise agent's random stream (as single-bulldozer demonstrations
        always did); the team heuristic, deterministic, is evaluated on every env."""
        if self.name == "team":
            return self.policy(obs, core)[idx]
        if core.config.observation_view != "global":  # the clockwise agent reads the grid
            obs = core.observe_global()
        return self.policy(obs[idx], positions=(core.pos[idx], core.alive[idx]),
                           origins=core.origins[idx])


class _Collector:
    """Scripted attempts on a batch of B envs, each env's trajectory in its own buffers.

    An attempt's outcome is stored by its start order: its (obs, actions, rewards, alive,
    died, masks) on success, None on failure. The attempts ``0 .. prefix - 1`` are all
    resolved,
    and the run stops once they hold ``n_episodes`` successes (or no attempt may start).
    """

    def __init__(self, config: FireConfig, B: int, seed: int, n_episodes: int,
                 max_attempts: int, policy: str, keep_deaths: bool):
        K = config.n_bulldozers
        self.core = FireCore(config, num_envs=B, seed=seed)
        self.demonstrator = _Demonstrator(policy, config, seed)
        self.n_episodes, self.max_attempts = n_episodes, max_attempts
        self.keep_deaths = keep_deaths
        self.L = 16  # per-env trajectory buffers of L steps, doubled on demand
        self.buf = dict(obs=np.zeros((B, self.L + 1, K) + config.observation_shape, np.uint8),
                        act=np.zeros((B, self.L + 1, K), np.int64),
                        rew=np.zeros((B, self.L, K), np.float32),
                        alive=np.zeros((B, self.L, K), np.bool_),  # at the step's start
                        died=np.zeros((B, self.L, K), np.bool_),
                        mask=np.zeros((B, self.L + 1, K, N_ACTIONS), np.int8))
        self.t = np.zeros(B, np.int64)          # steps so far in each env's episode
        self.active = np.ones(B, np.bool_)      # env runs an attempt
        self.attempt_id = np.arange(B)          # start order of the attempt each env runs
        self.started = B
        self.outcome: dict[int, tuple | None] = {}
        self.prefix = 0
        self.prefix_successes = 0

    def run(self) -> tuple[list[tuple], int]:
        """(the kept episodes in start order, the attempts that decided them)."""
        self.core.reset()
        self.obs = self.core.observe()
        self.buf["obs"][:, 0] = self.obs
        self.buf["mask"][:, 0] = self.core.action_masks()
        while self.prefix_successes < self.n_episodes and self.active.any():
            success, failed = self._step()
            if not (success.any() or failed.any()):
                continue
            self._resolve(success, failed)
            if self.prefix_successes >= self.n_episodes:
                break
            self._restart(np.flatnonzero(success | failed))
        kept = [self.outcome[i] for i in range(self.prefix) if self.outcome[i] is not None]
        return kept, self.prefix

    def _grow(self) -> None:
        """Double the buffers' steps."""
        self.buf = {k: np.concatenate([v, np.zeros_like(v[:, :self.L])], axis=1)
                    for k, v in self.buf.items()}
        self.L *= 2

    def _step(self) -> tuple[np.ndarray, np.ndarray]:
        """One step of every env: (attempts that succeeded, attempts that failed)."""
        if self.t.max() >= self.L:
            self._grow()
        core, ar, buf = self.core, np.arange(len(self.t)), self.buf
        act = self.demonstrator.act(self.obs, core)
        buf["act"][ar, self.t] = act
        buf["alive"][ar, self.t] = core.alive
        res = core.step(act)
        buf["rew"][ar, self.t] = res.rewards
        buf["died"][ar, self.t] = res.died
        self.t += self.active
        self.obs = core.observe()
        buf["obs"][ar, self.t] = self.obs
        buf["mask"][ar, self.t] = core.action_masks()
        return self._outcomes(res)

    def _outcomes(self, res) -> tuple[np.ndarray, np.ndarray]:
        """(succeeded, failed) on this step (module doc). Containment on the step the fire
        burnt out or the last bulldozer died fails: its transitions could not honestly be
        stored as non-terminal. Without ``keep_deaths`` any death fails the attempt."""
        ended = res.terminated | res.truncated | self.core.escaped | res.newly_contained
        success = self.active & res.newly_contained & ~res.terminated
        if not self.keep_deaths:
            died = res.died.any(axis=1)
            success &= ~died
            ended = ended | died
        return success, self.active & ~success & ended

    def _resolve(self, success: np.ndarray, failed: np.ndarray) -> None:
        if success.any():
            idx = np.flatnonzero(success)
            nxt = self.demonstrator.next_actions(self.obs, self.core, idx)
            self.buf["act"][idx, self.t[idx]] = nxt  # the actions it would take from s'
            for b in idx:
                self.outcome[int(self.attempt_id[b])] = self._episode(b)
        for b in np.flatnonzero(failed):
            self.outcome[int(self.attempt_id[b])] = None
        while self.prefix in self.outcome and self.prefix_successes < self.n_episodes:
            self.prefix_successes += self.outcome[self.prefix] is not None
            self.prefix += 1

    def _episode(self, b: int) -> tuple:
        """Env b's episode of n steps: copies of its (obs, act, mask) rows 0..n and its
        (rew, alive, died) rows 0..n - 1."""
        n, buf = int(self.t[b]), self.buf
        return (buf["obs"][b, :n + 1].copy(), buf["act"][b, :n + 1].copy(),
                buf["rew"][b, :n].copy(), buf["alive"][b, :n].copy(), buf["died"][b, :n].copy(),
                buf["mask"][b, :n + 1].copy())

    def _restart(self, finished: np.ndarray) -> None:
        """New attempts in the finished envs, as many as may still start."""
        n_new = min(len(finished), self.max_attempts - self.started)
        self.active[finished[n_new:]] = False
        if n_new <= 0:
            return
        mask = np.zeros(len(self.t), np.bool_)
        mask[finished[:n_new]] = True
        self.core.reset(mask)
        self.attempt_id[finished[:n_new]] = np.arange(self.started, self.started + n_new)
        self.started += n_new
        self.t[mask] = 0
        self.obs = self.core.observe()
        self.buf["obs"][mask, 0] = self.obs[mask]
        self.buf["mask"][mask, 0] = self.core.action_masks()[mask]


# --------------------------------------------------------------------------------------
# file format
# --------------------------------------------------------------------------------------
def save_demos(path, transitions: Transitions, config: FireConfig, seed: int) -> Path:
    """Write ``transitions`` and their metadata to one compressed ``.npz`` file."""
    path = Path(path)
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config": config.to_dict(),
        "seed": int(seed),
        "count": int(transitions.n_episodes),
        "transitions": int(len(transitions)),
        "n_bulldozers": int(config.n_bulldozers),
        "policy": transitions.policy,
        "keep_deaths": bool(transitions.keep_deaths),
    }
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:  # a file object: np.savez adds no ".npz" to the name
        np.savez_compressed(f, metadata=np.array(json.dumps(meta)),
                            **{k: getattr(transitions, k) for k in _ARRAYS + _TEAM_ARRAYS},
                            **{k: getattr(transitions, k) for k in _MASK_ARRAYS
                               if getattr(transitions, k) is not None})
    return path


def read_metadata(path) -> dict:
    """The metadata of a demonstrations file (raises like :func:`load_demos`)."""
    return _open(path)[0]


def _open(path):
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"demonstrations file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["metadata"][()]))
            arrays = {k: z[k] for k in _ARRAYS}
            arrays.update({k: z[k] for k in _TEAM_ARRAYS + _MASK_ARRAYS if k in z.files})
    except (zipfile.BadZipFile, OSError, KeyError, ValueError, EOFError) as e:
        raise ValueError(f"{str(path)!r} is not a readable ffire demonstrations file "
                         f"({type(e).__name__}: {e})") from e
    check_header(meta, path, FORMAT, FORMAT_VERSION, "demonstrations file")
    return meta, arrays


def load_demos(path, config: FireConfig) -> Transitions:
    """Read a demonstrations file, refusing one made under a different config.

    Every field of the config (grid size, number of bulldozers, dug-plane encoding and
    every rule, hence the scenario) must equal the file's; otherwise ``ValueError`` names
    each differing field with both values ("demonstrations were made for n_bulldozers=2,
    this run has 1"). A field the file does not record has its default.
    """
    meta, arrays = _open(path)
    try:
        have = FireConfig.from_dict(meta.get("config", {})).to_dict()
    except (TypeError, ValueError) as e:
        raise ValueError(f"{str(path)!r}: its config cannot be read ({e})") from None
    want = config.to_dict()
    diff = sorted(k for k in want if want[k] != have[k])
    if diff:
        detail = "; ".join(f"{k}={have[k]!r}, this run has {want[k]!r}" for k in diff)
        raise ValueError(f"{str(path)!r}: demonstrations were made for {detail} "
                         f"(regenerate them with `ffire demos`)")
    if config.n_bulldozers > 1 and not all(k in arrays for k in _TEAM_ARRAYS):
        raise ValueError(f"{str(path)!r}: no 'agents' or 'episode_steps' array for "
                         f"{config.n_bulldozers} bulldozers (corrupt demonstrations file?)")
    tr = Transitions(**arrays, policy=str(meta.get("policy", "clockwise")),
                     keep_deaths=bool(meta.get("keep_deaths", False)))
    if not _consistent(tr, meta, config):
        n = config.grid_size
        raise ValueError(f"{str(path)!r}: inconsistent arrays for a {n}x{n} grid with "
                         f"{config.n_bulldozers} bulldozer(s) (corrupt demonstrations file?)")
    return tr


def _consistent(tr: Transitions, meta: dict, config: FireConfig) -> bool:
    """Whether the arrays fit each other, the metadata and the config."""
    T, n, K = len(tr.actions), config.grid_size, config.n_bulldozers
    steps, lengths = tr.episode_steps, tr.episode_lengths
    return bool(
        tr.obs.shape == (T,) + config.observation_shape and tr.next_obs.shape == tr.obs.shape
        and all(len(getattr(tr, k)) == T for k in ("rewards", "next_actions", "dones", "agents"))
        and (tr.next_masks is None or tr.next_masks.shape == (T, N_ACTIONS))
        and int(lengths.sum()) == T and meta.get("transitions") == T
        and meta.get("n_bulldozers", K) == K and tr.policy in HEURISTICS
        and steps.shape == lengths.shape and np.all(steps >= 1)
        and np.all(steps <= lengths) and np.all(lengths <= K * steps)
        and (T == 0 or (tr.agents.min() >= 0 and tr.agents.max() < K)))
