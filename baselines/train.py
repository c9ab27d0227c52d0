"""``ffire train``: train one of the four learners over R seeds at once (SPEC §3).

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

Processes, resume: :mod:`baselines.workers`; the output folder (``config.json``,
``episodes.csv``, per-worker checkpoints and part CSVs): :mod:`baselines.runs`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import torch

from baselines.checkpoint import CheckpointError, write_json_atomic
from baselines.learner import (ADAM_FORMULAS, ALGOS, EPSILON_SCHEDULES, TARGET_MODES,
                               TARGET_UNITS, LearnerConfig, StackedLearner)
from baselines.networks import N_ACTIONS
from baselines.replay import REPLAY_MODES, Batch, RunStreams, StackedReplay
from baselines.runs import (CONFIG, EPISODES, TrainError, config_diff, identity, read_run_config,
                            run_config, sha256_file)
from ffire_marl.config import FireConfig
from ffire_marl.core import FireCore

# sub-stream tags: each run's seed is expanded into independent streams
_ENV, _AGENT, _INIT, _DEMOS = 1, 2, 3, 4


def derive_seed(seed: int, tag: int) -> int:
    """A 63-bit seed for sub-stream ``tag`` of run seed ``seed``."""
    ss = np.random.SeedSequence([int(seed) & (2**63 - 1), tag])
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


# --------------------------------------------------------------------------------------
# the trainer
# --------------------------------------------------------------------------------------
class Trainer:
    """R stacked runs of one learner configuration; see the module docstring."""

    def __init__(self, fire: FireConfig, learner: LearnerConfig, seeds: list[int], episodes: int,
                 demos=None):
        """``demos``: None, an int (episodes generated per run), or a Transitions object
        (the same transitions prefilled into every run)."""
        if fire.n_bulldozers != 1:
            raise TrainError("the learners are single-agent: n_bulldozers must be 1")
        self.fire, self.lcfg = fire, learner
        self.seeds = [int(s) for s in seeds]
        self.R = R = len(self.seeds)
        if R < 1:
            raise TrainError("at least one seed is needed")
        self.episodes = int(episodes)
        N, C = fire.grid_size, fire.n_planes
        self.D = C * N * N
        self.sarsa = learner.target_rule == "sarsa"

        self.core = FireCore(fire, num_envs=R)
        self.core.seed_each([derive_seed(s, _ENV) for s in self.seeds])
        self.learner = StackedLearner(learner, R, self.D,
                                      init_seeds=[[s & (2**63 - 1), _INIT] for s in self.seeds])
        self.replay = StackedReplay(R, self.D, learner.replay_capacity, learner.replay_mode)
        self.streams = RunStreams([[s & (2**63 - 1), _AGENT] for s in self.seeds])
        self.batch = Batch(R, learner.batch_size, self.D)
        self._prefill(demos)

        self.iteration = 0
        self.episodes_done = np.zeros(R, np.int64)
        self.env_steps = np.zeros(R, np.int64)
        self.ep_return = np.zeros(R, np.float64)
        self.ep_len = np.zeros(R, np.int64)
        self.ep_died = np.zeros(R, np.bool_)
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
            from baselines.demos import generate_demos

            for r, s in enumerate(self.seeds):
                tr = generate_demos(self.fire, int(demos), seed=derive_seed(s, _DEMOS))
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
        self.ep_return[active] += rew[active]
        self.ep_len[active] += 1
        self.env_steps[active] += 1
        self.ep_died[active] |= res.died[active, 0]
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
            ended.append((int(r), int(self.episodes_done[r]), float(self.ep_return[r]),
                          int(self.ep_len[r]), bool(self.ep_died[r]), bool(core.contained[r])))
        reset = np.zeros(self.R, np.bool_)
        if len(ended_runs):
            self.episodes_done[ended_runs] += 1
            self.ep_return[ended_runs] = 0.0
            self.ep_len[ended_runs] = 0
            self.ep_died[ended_runs] = False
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
            ep_return=self.ep_return.copy(), ep_len=self.ep_len.copy(),
            ep_died=self.ep_died.copy(), act=self.act.copy(), obs=self._obs.copy(),
            demo_transitions=self.demo_transitions.copy(),
            learner=self.learner.state_dict(), replay=self.replay.state_dict(),
            streams=self.streams.state.copy(),
            core=self.core.state_dict(),
        )

    def load_state_dict(self, d: dict) -> None:
        if list(d["seeds"]) != self.seeds or int(d["episodes"]) != self.episodes:
            raise CheckpointError("checkpoint was written for other seeds or episode count")
        self.iteration = int(d["iteration"])
        self.started = bool(d["started"])
        self.updates = int(d["updates"])
        for k in ("episodes_done", "env_steps", "ep_return", "ep_len", "ep_died", "act",
                  "demo_transitions"):
            getattr(self, k)[:] = d[k]
        self._obs[:] = d["obs"]
        self.learner.load_state_dict(d["learner"])
        self.replay.load_state_dict(d["replay"])
        self.streams.state[:] = d["streams"]
        try:
            self.core.load_state_dict(d["core"])
        except ValueError as e:
            raise CheckpointError(f"checkpoint: {e}") from None


# --------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    from baselines.rollout import add_config_arguments, int_at_least, positive_int

    parser.add_argument("--algo", choices=tuple(ALGOS), default=None,
                        help="learner: q, sarsa, dueling-q or dueling-sarsa (required for a new run)")
    parser.add_argument("--demos", type=int_at_least(0), default=None,
                        help="demonstration episodes generated per run and prefilled (default 0)")
    parser.add_argument("--demos-file", default=None, metavar="F",
                        help="prefill every run with this `ffire demos` file instead")
    parser.add_argument("--episodes", type=positive_int, default=None,
                        help="episodes per run (default 10000)")
    parser.add_argument("--seeds", type=positive_int, default=None,
                        help="number of runs (seeds), trained together (default 10)")
    parser.add_argument("--seed0", type=int, default=None,
                        help="first seed; runs use seed0, seed0+1, ... (default 0)")
    parser.add_argument("--out", default=None, metavar="DIR", help="output folder")
    parser.add_argument("--resume", nargs="?", const=True, default=None, metavar="DIR",
                        help="continue the run in DIR (or in --out) from its checkpoint")
    parser.add_argument("--checkpoint-every", type=positive_int, default=500, metavar="N",
                        help="checkpoint every N episodes of the slowest run (default 500)")
    parser.add_argument("--threads", type=positive_int, default=1,
                        help="torch threads per process (default 1: processes beat threads here)")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="processes the seeds are split over (default: min(CPUs, seeds, 2)); "
                             "part of the run's identity (the stacking changes float rounding)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    g = parser.add_argument_group("learner options (defaults: the implementation, SPEC §3)")
    g.add_argument("--target-update-unit", choices=TARGET_UNITS, default=None,
                   help="refresh the target network every 20 'steps' (default) or 'episodes'")
    g.add_argument("--target-mode", choices=TARGET_MODES, default=None,
                   help="'full' 4-vector target (default) or 'masked' TD on the taken action")
    g.add_argument("--epsilon-schedule", choices=tuple(EPSILON_SCHEDULES), default=None,
                   help="'implementation' (default): 0.01+0.99exp(-0.005e); "
                        "'table': 0.005+0.995exp(-0.01e)")
    g.add_argument("--replay-mode", choices=REPLAY_MODES, default=None,
                   help="'implementation' (default): unbounded with demos; 'bounded': FIFO")
    g.add_argument("--replay-capacity", type=positive_int, default=None, help="default 20000")
    g.add_argument("--adam-formula", choices=ADAM_FORMULAS, default=None,
                   help="'keras' (default) or 'torch' placement of Adam's epsilon")
    g.add_argument("--lr", type=float, default=None, help="Adam learning rate (default 0.005)")
    g.add_argument("--gamma", type=float, default=None, help="discount (default 0.999)")
    g.add_argument("--batch-size", type=positive_int, default=None, help="default 32")
    g.add_argument("--target-update", type=positive_int, default=None, help="default 20")
    g.add_argument("--hidden", type=positive_int, default=None, help="hidden units (default 50)")
    add_config_arguments(parser, multi_agent=False)
    # None = "not given", so --resume can tell explicit flags from defaults
    parser.set_defaults(grid_size=None, reward_mode=None, max_cycles=None, invert_dug_plane=None)


_LEARNER_FLAGS = ("target_update_unit", "target_mode", "epsilon_schedule", "replay_mode",
                  "replay_capacity", "adam_formula", "lr", "gamma", "batch_size",
                  "target_update", "hidden")
_FIRE_FLAGS = ("grid_size", "reward_mode", "max_cycles", "invert_dug_plane")


def _requested_config(args, base: dict | None) -> dict:
    """The run config the command line asks for; ``base`` (a saved config) fills in
    everything not given explicitly."""
    if base is None:
        if args.algo is None:
            raise TrainError("--algo is required for a new run")
        fire_kw = {}
        learner = LearnerConfig.for_algo(args.algo).to_dict()
        seeds_n, seed0, episodes = 10, 0, 10000
    else:
        fire_kw = dict(base["fire_config"])
        learner = dict(base["learner"])
        seeds_n, seed0, episodes = len(base["seeds"]), base["seeds"][0], base["episodes"]
        if args.algo is not None:
            rule, head = ALGOS[args.algo]
            learner.update(target_rule=rule, head=head)
    for k in _FIRE_FLAGS:
        v = getattr(args, k, None)
        if v is not None:
            fire_kw[k] = v
    for k in _LEARNER_FLAGS:
        v = getattr(args, k, None)
        if v is not None:
            learner[k] = v
    try:
        fire = FireConfig.from_dict(fire_kw) if fire_kw else FireConfig()
        lcfg = LearnerConfig.from_dict(learner)
    except (ValueError, TypeError) as e:
        raise TrainError(str(e)) from None
    if fire.n_bulldozers != 1:
        raise TrainError("the learners are single-agent (n_bulldozers must be 1)")
    seeds_n = args.seeds if args.seeds is not None else seeds_n
    seed0 = args.seed0 if args.seed0 is not None else seed0
    episodes = args.episodes if args.episodes is not None else episodes
    if args.workers is not None:
        workers = args.workers
    elif base is not None:
        workers = base.get("workers", 1)
    else:
        workers = min(os.cpu_count() or 1, 2)
    workers = min(workers, seeds_n)

    if args.demos_file is not None:
        from baselines.demos import load_demos

        try:
            tr = load_demos(args.demos_file, fire)
        except (ValueError, FileNotFoundError) as e:
            raise TrainError(f"--demos-file: {e}") from None
        if args.demos is not None and args.demos != tr.n_episodes:
            raise TrainError(f"--demos {args.demos} but {args.demos_file!r} holds "
                             f"{tr.n_episodes} demonstration episodes")
        demos = dict(source="file", episodes=int(tr.n_episodes), transitions=int(len(tr)),
                     file=str(Path(args.demos_file).resolve()), sha256=sha256_file(args.demos_file))
    elif args.demos is not None:
        demos = (dict(source="generated", episodes=int(args.demos), seeding="per run")
                 if args.demos > 0 else dict(source="none", episodes=0))
    elif base is not None:
        demos = base["demos"]
    else:
        demos = dict(source="none", episodes=0)
    return run_config(fire, lcfg, list(range(seed0, seed0 + seeds_n)), episodes, demos,
                      checkpoint_every=args.checkpoint_every, threads=args.threads,
                      workers=workers,
                      command=["ffire", "train"] + sys.argv[2:] if sys.argv[1:2] == ["train"] else None)


def prepare_run(args) -> tuple[Path, dict, bool]:
    """Validate the command line against the output folder; returns (dir, config, resume).

    Nothing is written before every check has passed.
    """
    resume = args.resume is not None
    out = args.resume if isinstance(args.resume, str) else args.out
    if out is None:
        raise TrainError("--out DIR is required (or --resume DIR)")
    if isinstance(args.resume, str) and args.out is not None and \
            Path(args.out).resolve() != Path(args.resume).resolve():
        raise TrainError(f"--resume {args.resume!r} and --out {args.out!r} name different folders")
    out = Path(out)
    if resume:
        saved = read_run_config(out, "--resume: ")
        cfg = _requested_config(args, saved)
        diff = config_diff(identity(saved), identity(cfg))
        if diff:
            raise TrainError(f"--resume: the options given differ from the run in {str(out)!r}: "
                             + "; ".join(diff))
        cfg = dict(saved, checkpoint_every=cfg["checkpoint_every"], threads=cfg["threads"])
        return out, cfg, True
    cfg = _requested_config(args, None)
    if out.exists():
        held = [n for n in (CONFIG, EPISODES, "workers") if (out / n).exists()]
        if held:
            what = "another run" if (out / CONFIG).exists() and \
                _differs(out / CONFIG, cfg) else "a run"
            raise TrainError(f"{str(out)!r} already holds {what} ({', '.join(held)}); pass --resume "
                             f"to continue it (same options) or choose another --out")
    return out, cfg, False


def _differs(path: Path, cfg: dict) -> bool:
    try:
        return bool(config_diff(identity(json.loads(path.read_text())), identity(cfg)))
    except (ValueError, OSError):
        return True


def main(args: argparse.Namespace) -> int:
    from baselines.workers import train_run  # (baselines.workers imports Trainer from here)

    torch.set_num_threads(args.threads)
    out = None
    try:
        out, cfg, resume = prepare_run(args)
        out.mkdir(parents=True, exist_ok=True)
        if not resume:
            write_json_atomic(out / CONFIG, cfg)
        summary = train_run(out, cfg, resume=resume, progress=not args.no_progress)
    except TrainError as e:
        print(f"ffire train: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        where = f"`ffire train --resume {out}` continues the run" if out else "nothing written"
        print(f"ffire train: interrupted; {where}", file=sys.stderr)
        return 130
    if summary["already_complete"]:
        print(f"{out}: the run is already complete")
        return 0
    print(f"{out}: {describe_summary(summary, resume)}")
    return 0


def describe_summary(summary: dict, resume: bool) -> str:
    """One line on a finished `train_run`. Its totals count every invocation of the run,
    so the rate divides them by the run's elapsed time, not by this invocation's."""
    rate = summary["updates"] / max(summary["elapsed_s"], 1e-9)
    took = (f"{summary['wall_s']:.1f} s this time, {summary['elapsed_s']:.1f} s in all"
            if resume else f"{summary['wall_s']:.1f} s")
    return (f"{summary['episodes']} episodes, {summary['env_steps']} steps, "
            f"{summary['updates']} updates in {took} with {summary['workers']} worker(s) "
            f"({rate:.0f} updates/s)")
