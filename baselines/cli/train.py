"""``ffire train``: one of the four learners over R seeds, trained together.

The training itself is :class:`baselines.learning.trainer.Trainer`, run in worker
processes by :func:`baselines.runs.workers.train_run`; this module turns the command
line into a run config, checks it against the output folder (nothing is written before
every check has passed) and prints the outcome.

Demonstrations: with ``--demos K`` each run generates its own K successful scripted
episodes, seeded from the run seed, as the authors' runs each collected their own;
``--demos-file F`` loads one file and prefills every run with the same transitions.
``--preset`` chooses the rules (default ``paper``; ``implementation`` is what
``ffire reproduce`` runs).

The learner: ``--learner-preset`` (default ``paper``, the authors' implementation;
``modern``, today's DQN practice: :data:`baselines.learning.config.LEARNER_PRESETS`)
sets its fields first, then ``--algo`` its target rule and head, then every learner
flag given goes on top. On ``--resume`` the saved learner is kept unless a learner flag
or ``--learner-preset`` is given (then it is rebuilt that way and must match). The
preset's name is recorded in ``config.json`` as ``learner_preset`` when it is not
``paper`` (a config without the key, any written before presets included, is a
``paper`` run's).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import torch

from baselines.agents.demos import load_demos
from baselines.cli.options import add_config_arguments, given_fire_flags, int_at_least, positive_int
from baselines.learning.config import (ACTIVATIONS, ADAM_FORMULAS, ALGOS, EPSILON_SCHEDULES,
                                       LEARNER_PRESETS, LOSSES, MIXERS, NETS, REPLAY_MODES,
                                       TARGET_MODES, TARGET_UNITS, LearnerConfig, learner_preset,
                                       mixer_problem)
from baselines.runs.checkpoint import write_json_atomic
from baselines.runs.config import DemoSource, RunConfig, run_config
from baselines.runs.folder import (CONFIG, EPISODES_CSV, RunError, config_diff, identity,
                                   read_run_config, sha256_file)
from baselines.runs.workers import train_run
from ffire_marl.config import PRESETS, FireConfig

LEARNER_FLAGS = ("target_update_unit", "target_mode", "epsilon_schedule", "epsilon_lag", "replay_mode",
                 "replay_capacity", "adam_formula", "lr", "gamma", "batch_size",
                 "target_update", "hidden", "net", "mixer", "action_mask",
                 "activation", "hidden_layers", "loss", "double_q", "n_step",
                 "demo_margin_weight", "demo_margin", "epsilon_decay_steps", "envs_per_run",
                 "replay_ratio", "learning_starts")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", choices=tuple(ALGOS), default=None,
                        help="learner: q, sarsa, dueling-q or dueling-sarsa (required for a new run)")
    parser.add_argument("--demos", type=int_at_least(0), default=None,
                        help="demonstration episodes generated per run and prefilled (default 0)")
    parser.add_argument("--demos-file", default=None, metavar="F",
                        help="prefill every run with this `ffire demos` file instead")
    parser.add_argument("--episodes", type=positive_int, default=None,
                        help="episodes per run (default 10000)")
    parser.add_argument("--max-env-steps", type=positive_int, default=None, metavar="N",
                        help="also stop each run once it has taken N env steps (all its envs "
                             "together); the episodes still playing then are dropped "
                             "(default: no limit)")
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
                        help="torch threads per process (default 1: processes beat threads "
                             "on these small matrices)")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="processes the seeds are split over (default: min(CPUs, seeds, 2)); "
                             "part of the run's identity (the stacking changes float rounding)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    _add_learner_arguments(parser)
    # no preset default: --resume must tell a preset given from one not given
    add_config_arguments(parser, preset_default=None)


def _add_learner_arguments(parser: argparse.ArgumentParser) -> None:
    """The learner's flags (``LEARNER_FLAGS``) and ``--learner-preset``."""
    g = parser.add_argument_group("learner options (defaults: the implementation's)")
    g.add_argument("--learner-preset", choices=tuple(LEARNER_PRESETS), default=None,
                   help="'paper' (default): the authors' learner; 'modern': today's DQN "
                        "practice (ReLU MLP 2x256, Huber, double Q, 3-step returns, 8 envs "
                        "per run, linear ε over steps, ...); --algo and the flags below "
                        "go on top")
    g.add_argument("--target-update-unit", choices=TARGET_UNITS, default=None,
                   help="refresh the target network every 20 'steps' (default) or 'episodes'")
    g.add_argument("--target-mode", choices=TARGET_MODES, default=None,
                   help="'full' 4-vector target (default) or 'masked' TD on the taken action")
    g.add_argument("--epsilon-schedule", choices=tuple(EPSILON_SCHEDULES), default=None,
                   help="'implementation' (default): 0.01+0.99exp(-0.005e); "
                        "'table': 0.005+0.995exp(-0.01e) (e: episodes); 'linear-steps': "
                        "1 down to 0.05 over --epsilon-decay-steps env steps of the run")
    g.add_argument("--epsilon-decay-steps", type=positive_int, default=None,
                   help="the 'linear-steps' schedule's length in env steps (default 50000)")
    g.add_argument("--epsilon-lag", type=int_at_least(0), default=None,
                   help="episode e runs with ε(e − LAG) (default 0; the authors' loop: 1)")
    g.add_argument("--replay-mode", choices=REPLAY_MODES, default=None,
                   help="'implementation' (default): unbounded with demos; 'bounded': FIFO; "
                        "'demos-kept': demos kept for good beside a FIFO of the run's own")
    g.add_argument("--replay-capacity", type=positive_int, default=None, help="default 20000")
    g.add_argument("--adam-formula", choices=ADAM_FORMULAS, default=None,
                   help="'keras' (default) or 'torch' placement of Adam's epsilon")
    g.add_argument("--lr", type=float, default=None, help="Adam learning rate (default 0.005)")
    g.add_argument("--gamma", type=float, default=None, help="discount (default 0.999)")
    g.add_argument("--batch-size", type=positive_int, default=None, help="default 32")
    g.add_argument("--target-update", type=positive_int, default=None, help="default 20")
    g.add_argument("--hidden", type=positive_int, default=None,
                   help="hidden units per layer of the MLP (default 50)")
    g.add_argument("--hidden-layers", type=positive_int, default=None,
                   help="hidden layers of the MLP (default 1)")
    g.add_argument("--activation", choices=ACTIVATIONS, default=None,
                   help="the MLP's hidden units: 'sigmoid' (default) or 'relu'")
    g.add_argument("--net", choices=NETS, default=None,
                   help="value network: 'mlp' (default, the paper's), 'cnn' (two 3x3 "
                        "convolutions, global average pooling, the same heads) or 'cnn-flat'")
    g.add_argument("--loss", choices=LOSSES, default=None,
                   help="'mse' (default) or 'huber' (δ = 1) on the TD error")
    g.add_argument("--double-q", action=argparse.BooleanOptionalAction, default=None,
                   help="double Q-learning: s' action by the online net, its value by the "
                        "target net (Q-learning only; default off)")
    g.add_argument("--n-step", type=positive_int, default=None,
                   help="n-step returns (default 1, the one-step target)")
    g.add_argument("--demo-margin-weight", type=float, default=None,
                   help="λ of DQfD's large-margin loss on demonstrations (default 0: off)")
    g.add_argument("--demo-margin", type=float, default=None,
                   help="the margin l(a_E, a) of that loss (default 0.8)")
    g.add_argument("--envs-per-run", type=positive_int, default=None,
                   help="envs each run plays at once, sharing its net and replay (default 1)")
    g.add_argument("--replay-ratio", type=float, default=None,
                   help="minibatch updates per env step of a run (default 1)")
    g.add_argument("--learning-starts", type=int_at_least(0), default=None,
                   help="env steps of a run before its first update (default 0)")
    g.add_argument("--mixer", choices=MIXERS, default=None,
                   help="k bulldozers: 'none' (default, independent learners sharing the net) "
                        "or 'vdn' (the team's Q is the sum of the bulldozers' Qs, trained on "
                        "joint transitions and the team reward; needs k > 1, "
                        "--reward-sharing team)")
    g.add_argument("--action-mask", action=argparse.BooleanOptionalAction, default=None,
                   help="use the env's action mask: explore and act among the allowed moves, "
                        "bootstrap from the best allowed one (default off: the paper's "
                        "learners are unmasked); evaluate/show apply it too")


# --------------------------------------------------------------------------------------
# the run config the command line asks for
# --------------------------------------------------------------------------------------
def _fire(args, base: dict | None) -> FireConfig:
    """The rules: the saved ones (or the paper preset), then the preset, then the flags."""
    fire = dict(base["fire_config"]) if base is not None else dict(PRESETS["paper"])
    if args.preset is not None:
        fire.update(PRESETS[args.preset])
    fire.update(given_fire_flags(args))
    return FireConfig.from_dict(fire)


def _learner(args, base: dict | None) -> tuple[LearnerConfig, str]:
    """The learner and its preset's name: the preset's fields, then the algorithm's rule
    and head, then the flags given; on resume the saved learner (and preset) unless
    ``--learner-preset`` is given, with ``--algo`` and the flags on top."""
    flags = {k: getattr(args, k) for k in LEARNER_FLAGS if getattr(args, k) is not None}
    if base is None and args.algo is None:
        raise RunError("--algo is required for a new run")
    if base is None or args.learner_preset is not None:
        algo = args.algo if args.algo is not None else LearnerConfig.from_dict(base["learner"]).algo
        preset = args.learner_preset or "paper"
        return learner_preset(preset, algo, **flags), preset
    learner = dict(base["learner"])
    if args.algo is not None:
        rule, head = ALGOS[args.algo]
        learner.update(target_rule=rule, head=head)
    learner.update(flags)
    return LearnerConfig.from_dict(learner), RunConfig.from_dict(base).learner_preset


def _demos(args, fire: FireConfig, base: dict | None) -> DemoSource:
    """The demonstrations of the run (a file is read and hashed now)."""
    if args.demos_file is not None:
        try:
            tr = load_demos(args.demos_file, fire)
        except (ValueError, FileNotFoundError) as e:
            raise RunError(f"--demos-file: {e}") from None
        if args.demos is not None and args.demos != tr.n_episodes:
            raise RunError(f"--demos {args.demos} but {args.demos_file!r} holds "
                           f"{tr.n_episodes} demonstration episodes")
        return DemoSource.from_file(Path(args.demos_file).resolve(), tr.n_episodes, len(tr),
                                    sha256_file(args.demos_file))
    if args.demos is not None:
        return DemoSource.generated(args.demos)
    return DemoSource.from_dict(base["demos"] if base is not None else None)


def requested_config(args, base: dict | None) -> dict:
    """The run config the command line asks for; ``base`` (a saved config) fills in
    everything not given explicitly."""
    try:
        fire, (lcfg, preset) = _fire(args, base), _learner(args, base)
    except (ValueError, TypeError) as e:
        raise RunError(str(e)) from None
    problem = mixer_problem(lcfg, fire.n_bulldozers, fire.reward_sharing)
    if problem:
        raise RunError(problem)
    if base is None:
        seeds_n, seed0, episodes, workers = 10, 0, 10000, min(os.cpu_count() or 1, 2)
        max_env_steps = None
    else:
        seeds_n, seed0, episodes = len(base["seeds"]), base["seeds"][0], base["episodes"]
        workers, max_env_steps = base.get("workers", 1), base.get("max_env_steps")
    seeds_n = args.seeds if args.seeds is not None else seeds_n
    seed0 = args.seed0 if args.seed0 is not None else seed0
    episodes = args.episodes if args.episodes is not None else episodes
    max_env_steps = args.max_env_steps if args.max_env_steps is not None else max_env_steps
    workers = min(args.workers if args.workers is not None else workers, seeds_n)
    command = ["ffire", "train"] + sys.argv[2:] if sys.argv[1:2] == ["train"] else None
    return run_config(fire, lcfg, list(range(seed0, seed0 + seeds_n)), episodes,
                      _demos(args, fire, base), checkpoint_every=args.checkpoint_every,
                      threads=args.threads, workers=workers, command=command,
                      learner_preset=preset, max_env_steps=max_env_steps)


def prepare_run(args) -> tuple[Path, dict, bool]:
    """Validate the command line against the output folder; returns (dir, config, resume).

    Nothing is written before every check has passed.
    """
    resume = args.resume is not None
    out = args.resume if isinstance(args.resume, str) else args.out
    if out is None:
        raise RunError("--out DIR is required (or --resume DIR)")
    if isinstance(args.resume, str) and args.out is not None and \
            Path(args.out).resolve() != Path(args.resume).resolve():
        raise RunError(f"--resume {args.resume!r} and --out {args.out!r} name different folders")
    out = Path(out)
    if resume:
        saved = read_run_config(out, "--resume: ")
        cfg = requested_config(args, saved)
        diff = config_diff(identity(saved), identity(cfg))
        if diff:
            raise RunError(f"--resume: the options given differ from the run in {str(out)!r}: "
                           + "; ".join(diff))
        return out, dict(saved, checkpoint_every=cfg["checkpoint_every"], threads=cfg["threads"]), True
    cfg = requested_config(args, None)
    held = [n for n in (CONFIG, EPISODES_CSV, "workers") if (out / n).exists()]
    if held:
        what = "another run" if (out / CONFIG).exists() and _differs(out / CONFIG, cfg) else "a run"
        raise RunError(f"{str(out)!r} already holds {what} ({', '.join(held)}); pass --resume "
                       f"to continue it (same options) or choose another --out")
    return out, cfg, False


def _differs(path: Path, cfg: dict) -> bool:
    try:
        return bool(config_diff(identity(json.loads(path.read_text())), identity(cfg)))
    except (ValueError, OSError, RunError):
        return True


# --------------------------------------------------------------------------------------
# the command
# --------------------------------------------------------------------------------------
def main(args: argparse.Namespace) -> int:
    torch.set_num_threads(args.threads)
    out = None
    try:
        out, cfg, resume = prepare_run(args)
        out.mkdir(parents=True, exist_ok=True)
        if not resume:
            write_json_atomic(out / CONFIG, cfg)
        summary = train_run(out, cfg, resume=resume, progress=not args.no_progress)
    except RunError as e:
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
