"""``ffire show``: one short episode through the PettingZoo API, printed and saved.

Runs the clockwise scripted agent (or random valid moves) on the parallel env, prints
text frames to the terminal and the episode's summary, and writes the episode as a GIF
and its last frame as a PNG. It is the smallest end-to-end run of the project.
"""

from __future__ import annotations

import argparse

import numpy as np
from PIL import Image

from baselines.agents.scripted import ClockwiseAgent
from baselines.cli.options import positive_int
from ffire_marl import forest_fire_v0
from ffire_marl.config import SCENARIOS
from ffire_marl.render import ansi, save_gif


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", choices=list(SCENARIOS), default="paper",
                        help="named richer-fire setting (docs/environment.md, Scenarios)")
    parser.add_argument("--grid-size", type=positive_int, default=10, help="N (grid is N x N)")
    parser.add_argument("--n-bulldozers", type=positive_int, default=1, help="k bulldozers")
    parser.add_argument("--policy", choices=["clockwise", "random"], default="clockwise",
                        help="scripted clockwise agent, or uniformly random valid moves")
    parser.add_argument("--seed", type=int, default=0, help="seed of the episode and the policy")
    parser.add_argument("--every", type=positive_int, default=10, help="print every k-th frame")
    parser.add_argument("--gif", default="ffire_episode.gif", help="GIF of the episode ('' to skip)")
    parser.add_argument("--png", default="ffire_episode.png", help="PNG of a frame ('' to skip)")
    parser.add_argument("--png-step", type=int, default=-1,
                        help="the PNG's frame: after this many steps (-1: the last)")


def main(args: argparse.Namespace) -> int:
    env = forest_fire_v0.parallel_env(scenario=args.scenario, grid_size=args.grid_size,
                                      n_bulldozers=args.n_bulldozers, render_mode="rgb_array")
    observations, infos = env.reset(seed=args.seed)
    agents = {a: ClockwiseAgent(env.config, seed=args.seed + i) for i, a in enumerate(env.agents)}
    rng = np.random.default_rng(args.seed)
    frames = [env.render()]
    returns = dict.fromkeys(env.possible_agents, 0.0)
    t = 0
    while env.agents:
        if args.policy == "clockwise":
            origins = env.core.origins[0]  # the ring goes around the nearest fire
            actions = {a: agents[a].act(observations[a], origins) for a in env.agents}
        else:
            actions = {a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]) if
                                         infos[a]["action_mask"].any() else np.arange(4)))
                       for a in env.agents}
        observations, rewards, _, _, infos = env.step(actions)
        t += 1
        for a, r in rewards.items():
            returns[a] += r
        frames.append(env.render())
        if t % args.every == 0 or not env.agents:
            print(f"step {t}  rewards {rewards}\n{ansi(env.core)}\n")
    core = env.core
    print(f"episode over after {t} steps: returns {returns}, contained={bool(core.contained[0])}, "
          f"undamaged={core.undamaged_fraction[0]:.0%}")
    if args.gif:
        save_gif(frames, args.gif, fps=env.metadata["render_fps"])
        print(f"wrote {args.gif} ({len(frames)} frames)")
    if args.png:
        Image.fromarray(frames[min(args.png_step, len(frames) - 1)]).save(args.png)
        print(f"wrote {args.png}")
    env.close()
    return 0
