"""The scripted policies by name: the one choice of a heuristic that the command line
(``ffire baseline``, ``ffire demos``, ``ffire show``), the demonstrations and the
multi-bulldozer benchmark all read.

Each is a batched policy, ``policy(obs (B, k, C, N, N), core) -> actions (B, k)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from baselines.agents.scripted import ClockwisePolicy
from baselines.agents.team import TeamPolicy
from ffire_marl.config import FireConfig


@dataclass(frozen=True)
class Heuristic:
    name: str    # on the command line and in files (a demonstrations file's policy)
    title: str   # as a summary prints it
    about: str   # one line for --help
    make: Callable  # (config, seed) -> the batched policy


HEURISTICS: dict[str, Heuristic] = {h.name: h for h in (
    Heuristic("clockwise", "clockwise baseline", "the paper's agent, each bulldozer on its own",
              lambda config, seed: ClockwisePolicy(config, seed)),
    # deterministic: it draws no random numbers, so it ignores the seed
    Heuristic("team", "team heuristic", "the bulldozers share one ring around the fire",
              lambda config, seed: TeamPolicy(config)),
)}


def heuristic(name: str) -> Heuristic:
    """The heuristic called ``name`` (``ValueError`` naming the choices otherwise)."""
    if name not in HEURISTICS:
        raise ValueError(f"unknown heuristic {name!r}; choose from {tuple(HEURISTICS)}")
    return HEURISTICS[name]


def make_heuristic(name: str, config: FireConfig, seed: int | None = 0):
    """The batched policy of heuristic ``name`` under ``config``, its random stream (if
    it draws one) seeded ``seed``."""
    return heuristic(name).make(config, seed)
