"""Command-line pieces the commands share: argparse types, the rule options and the
printed summary of episodes."""

from __future__ import annotations

import argparse
import math

from ffire_marl.config import (OBSERVATION_VIEWS, PRESETS, REWARD_MODES, REWARD_SHARINGS,
                               FireConfig, preset)

FIRE_FLAGS = ("grid_size", "reward_mode", "max_cycles", "invert_dug_plane",
              "hide_after_offgrid_move", "n_bulldozers", "reward_sharing", "observation_view",
              "view_radius")
"""The FireConfig fields the commands take as flags (``--grid-size`` ...)."""


def int_at_least(minimum: int):
    """An argparse type: an integer >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {v}")
        return v

    parse.__name__ = f"int>={minimum}"
    return parse


positive_int = int_at_least(1)
"""argparse type: an integer >= 1."""


def add_config_arguments(parser: argparse.ArgumentParser, *, multi_agent: bool = True,
                         preset_default: str | None = "paper") -> None:
    """Options for the rules: a preset, then flags that change single fields. A flag
    that is not given is None, so that a command can tell it from a default."""
    g = parser.add_argument_group("simulator (default: the paper preset)")
    g.add_argument("--preset", choices=tuple(PRESETS), default=preset_default,
                   help="rule preset: 'paper' (the observation as described) or "
                        "'implementation' (as the authors' code drew it: plane 2 as 1 = not "
                        "dug, a bulldozer hidden after a move off the grid)")
    g.add_argument("--grid-size", type=int, default=None, help="N of the N x N grid (default 10)")
    g.add_argument("--reward-mode", choices=REWARD_MODES, default=None,
                   help="'priority': one reward per step (implementation, default); "
                        "'sum': simultaneous rewards added (paper's text)")
    g.add_argument("--max-cycles", type=positive_int, default=None,
                   help="step limit, reported as truncation (default: none)")
    g.add_argument("--invert-dug-plane", action="store_true", default=None,
                   help="observation plane 2 as the implementation fed it (1 = not dug)")
    g.add_argument("--hide-after-offgrid-move", action="store_true", default=None,
                   help="a bulldozer that tried to leave the grid is missing from the "
                        "observations until its next move, as the authors' code drew it")
    g.add_argument("--observation-view", choices=OBSERVATION_VIEWS, default=None,
                   help="'global': the whole grid's planes (default, the paper); "
                        "'egocentric': each bulldozer's planes centred on its cell, with an "
                        "'outside' plane (docs/environment.md, 'Observation view')")
    g.add_argument("--view-radius", type=positive_int, default=None, metavar="R",
                   help="egocentric view only: crop it to (2R + 1) x (2R + 1) cells around "
                        "the bulldozer (default: the whole grid from every cell)")
    if multi_agent:
        g.add_argument("--n-bulldozers", type=positive_int, default=None,
                       help="bulldozers per environment (default 1, the paper)")
        g.add_argument("--reward-sharing", choices=REWARD_SHARINGS, default=None,
                       help="k > 1: 'team' (default) or 'individual' death penalty")
        g.add_argument("--agent-id-planes", action="store_true", default=None,
                       help="k extra observation planes, the observer's own all ones "
                            "(observation_planes=('agent_id',)), so a shared network can "
                            "tell the bulldozers apart")


def given_fire_flags(args: argparse.Namespace) -> dict:
    """The rule fields the command line set explicitly."""
    out = {k: getattr(args, k) for k in FIRE_FLAGS if getattr(args, k, None) is not None}
    if getattr(args, "agent_id_planes", None):
        out["observation_planes"] = ("agent_id",)
    return out


def config_from_args(args: argparse.Namespace) -> FireConfig:
    """The preset, with the fields the flags set."""
    return preset(args.preset or "paper", **given_fire_flags(args))


def format_summary(s: dict, config: FireConfig, what: str = "clockwise baseline") -> str:
    """The printed statistics of an :meth:`EpisodeLog.summary`."""
    n = config.grid_size
    lines = [
        f"{what}, {n}x{n}, {config.n_bulldozers} bulldozer(s), {s['episodes']} episodes",
        f"  mean return      {s['mean_return']:9.1f}  (std {s['std_return']:.1f}, "
        f"stderr {s['stderr_return']:.2f})",
        f"  min / max        {s['min_return']:9.1f} / {s['max_return']:.1f}",
        f"  death rate       {s['death_rate']:9.2%}",
        f"  containment rate {s['containment_rate']:9.2%}",
        f"  mean length      {s['mean_length']:9.1f} steps",
        f"  speed            {s['steps_per_s']:9.0f} steps/s",
    ]
    return "\n".join(lines)


def json_safe(d: dict) -> dict:
    """``d`` with NaN floats as None (JSON has no NaN)."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}
