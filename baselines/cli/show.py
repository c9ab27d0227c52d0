"""``ffire show``: one short episode through the PettingZoo API, printed and saved.

Runs a policy on the parallel env: the clockwise scripted agent, the team heuristic,
random valid moves, or a trained network (``--checkpoint`` a policy file or an ``ffire
train`` folder; ``--policy trained``: the Dueling-SARSA network shipped with the
package, 10 x 10, trained with 1000 demonstrations). It prints text frames and the
episode's summary, and writes the episode as a GIF and one frame as a PNG. It is the
smallest end-to-end run of the project.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from baselines.agents.heuristics import HEURISTICS, make_heuristic
from baselines.agents.scripted import ClockwiseAgent
from baselines.cli.options import positive_int
from baselines.experiments.evaluate import TrainedRuns
from baselines.runs.folder import RunError
from baselines.runs.policy_file import load_policy
from ffire_marl import forest_fire_v0
from ffire_marl.config import SCENARIOS
from ffire_marl.render import ansi, save_gif

SHIPPED_POLICY = Path(__file__).resolve().parents[1] / "data" / "dueling_sarsa_10x10_d1000.pt"
SHOWN_POLICIES = [*HEURISTICS, "random", "trained"]  # the heuristics, random moves, a network


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", choices=list(SCENARIOS), default=None,
                        help="named richer-fire setting (docs/environment.md, Scenarios; "
                             "default paper)")
    parser.add_argument("--grid-size", type=positive_int, default=None,
                        help="N (grid is N x N; default 10)")
    parser.add_argument("--n-bulldozers", type=positive_int, default=None,
                        help="k bulldozers (default 1)")
    parser.add_argument("--policy", choices=SHOWN_POLICIES, default=None,
                        help="scripted clockwise agent (default), the team heuristic, uniformly "
                             "random valid moves, or the shipped trained network")
    parser.add_argument("--checkpoint", default=None, metavar="PATH",
                        help="play a trained network: a policy file or an `ffire train` folder "
                             "(its first seed); the rules are the network's, and so is "
                             "its action mask (used when it was trained with one)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the episode and the policy")
    parser.add_argument("--every", type=positive_int, default=10, help="print every k-th frame")
    parser.add_argument("--gif", default="ffire_episode.gif", help="GIF of the episode ('' to skip)")
    parser.add_argument("--png", default="ffire_episode.png", help="PNG of a frame ('' to skip)")
    parser.add_argument("--png-step", type=int, default=-1,
                        help="the PNG's frame: after this many steps (-1: the last)")


def trained(path) -> tuple:
    """(greedy policy, its FireConfig) of a policy file or a run folder."""
    if Path(path).is_dir():
        runs = TrainedRuns(path)
        return runs.policy(0), runs.fire
    p = load_policy(path)
    return p.policy(), p.fire


def make_env(args: argparse.Namespace):
    """The env and, for a trained network, its policy; a rule flag that contradicts the
    network's rules is an error."""
    path = args.checkpoint or (SHIPPED_POLICY if args.policy == "trained" else None)
    if path is None:
        env = forest_fire_v0.parallel_env(scenario=args.scenario or "paper",
                                          grid_size=args.grid_size or 10,
                                          n_bulldozers=args.n_bulldozers or 1,
                                          render_mode="rgb_array")
        return env, None
    if args.policy not in (None, "trained"):
        raise RunError(f"--checkpoint plays the trained network; --policy {args.policy} too")
    if args.scenario is not None:
        raise RunError("--scenario: a trained network plays under its own rules")
    greedy, fire = trained(path)
    for flag, given, own in (("--grid-size", args.grid_size, fire.grid_size),
                             ("--n-bulldozers", args.n_bulldozers, fire.n_bulldozers)):
        if given is not None and given != own:
            raise RunError(f"{flag} {given}: the network was trained with {own}")
    return forest_fire_v0.parallel_env(config=fire, render_mode="rgb_array"), greedy


def actions_of(policy: str, env, observations, infos, agents, rng, greedy, team):
    if greedy is not None:
        obs = np.stack([observations[a] for a in env.agents])[None]
        masks = np.stack([infos[a]["action_mask"] for a in env.agents])[None]
        return dict(zip(env.agents, greedy(obs, masks=masks)[0].tolist()))
    if policy == "team":
        core = env.core
        acts = team(core.observe(), core)[0]
        return {a: int(acts[env.agent_name_mapping[a]]) for a in env.agents}
    if policy == "random":
        return {a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]) if
                                  infos[a]["action_mask"].any() else np.arange(4)))
                for a in env.agents}
    origins = env.core.origins[0]  # the ring goes around the nearest fire
    return {a: agents[a].act(observations[a], origins) for a in env.agents}


def main(args: argparse.Namespace) -> int:
    try:
        env, greedy = make_env(args)
    except RunError as e:
        print(f"ffire show: error: {e}", file=sys.stderr)
        return 2
    policy = args.policy or "clockwise"
    observations, infos = env.reset(seed=args.seed)
    agents = {a: ClockwiseAgent(env.config, seed=args.seed + i) for i, a in enumerate(env.agents)}
    team = make_heuristic("team", env.config) if policy == "team" else None
    rng = np.random.default_rng(args.seed)
    frames = [env.render()]
    returns = dict.fromkeys(env.possible_agents, 0.0)
    t = 0
    while env.agents:
        actions = actions_of(policy, env, observations, infos, agents, rng, greedy, team)
        observations, rewards, _, _, infos = env.step(actions)
        t += 1
        for a, r in rewards.items():
            returns[a] += r
        frames.append(env.render())
        if t % args.every == 0 or not env.agents:
            print(f"step {t}  rewards {rewards}\n{ansi(env.core)}\n")
    report(env, t, returns, frames, args)
    env.close()
    return 0


def report(env, t: int, returns: dict, frames: list, args: argparse.Namespace) -> None:
    core = env.core
    print(f"episode over after {t} steps: returns {returns}, contained={bool(core.contained[0])}, "
          f"undamaged={core.undamaged_fraction[0]:.0%}")
    if args.gif:
        save_gif(frames, args.gif, fps=env.metadata["render_fps"])
        print(f"wrote {args.gif} ({len(frames)} frames)")
    if args.png:
        Image.fromarray(frames[min(args.png_step, len(frames) - 1)]).save(args.png)
        print(f"wrote {args.png}")
