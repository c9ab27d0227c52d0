"""A trained policy on its own: one run's network, its rules and where it came from.

A run folder's checkpoints hold the replay too (tens of MB with demonstrations); a
policy file holds only what playing needs: one ``torch.save`` dict (``weights_only``
safe) with ``format``/``format_version``, the run's ``fire_config`` and ``learner``
config, the seed, the network's flat parameters ``online`` (1, P) and ``provenance``
(the commands that made it and the return it was measured at). ``ffire evaluate DIR
--save-policy F`` writes one; ``ffire show --checkpoint F`` plays it. The policy applies the action mask when its
learner was trained with one (``LearnerConfig.action_mask``; a file written before the
option existed has none and plays unmasked).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import torch

from baselines.agents.greedy import GreedyPolicy
from baselines.formats import check_header
from baselines.learning.config import LearnerConfig
from baselines.learning.learner import LearnerStateError, build_net
from baselines.runs.folder import RunError
from ffire_marl.config import FireConfig

POLICY_FORMAT = "ffire-policy"
POLICY_VERSION = 1


class PolicyFileError(RunError):
    pass


@dataclass
class TrainedPolicy:
    """One run's greedy policy and the rules it was trained under."""

    fire: FireConfig
    learner: LearnerConfig
    seed: int
    online: torch.Tensor  # (1, P)
    provenance: dict

    def policy(self) -> GreedyPolicy:
        D = math.prod(self.fire.observation_shape)
        net = build_net(self.learner, 1, D, self.fire.n_planes)
        if tuple(self.online.shape) != (1, net.n_params):
            raise LearnerStateError(f"the policy's parameters have shape {tuple(self.online.shape)}, "
                                    f"its {self.learner.net} needs (1, {net.n_params})")
        return GreedyPolicy(net.run_q_function(self.online, 0), masked=self.learner.action_mask)


def save_policy(path, policy: TrainedPolicy) -> Path:
    path = Path(path)
    torch.save(dict(format=POLICY_FORMAT, format_version=POLICY_VERSION,
                    fire_config=policy.fire.to_dict(), learner=policy.learner.to_dict(),
                    seed=int(policy.seed), online=policy.online.detach().clone(),
                    provenance=dict(policy.provenance)), path)
    return path


def load_policy(path) -> TrainedPolicy:
    """Read a policy file; a missing, corrupt or foreign file raises PolicyFileError."""
    path = Path(path)
    if not path.is_file():
        raise PolicyFileError(f"policy file {str(path)!r} does not exist")
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch/zip internals: report the file, not the trace
        raise PolicyFileError(f"policy file {str(path)!r} is corrupt and cannot be read "
                              f"({type(e).__name__})") from None
    check_header(raw, path, POLICY_FORMAT, POLICY_VERSION, "policy file", PolicyFileError)
    try:
        return TrainedPolicy(FireConfig.from_dict(raw["fire_config"]),
                             LearnerConfig.from_dict(raw["learner"]), int(raw["seed"]),
                             torch.as_tensor(raw["online"], dtype=torch.float32),
                             dict(raw.get("provenance", {})))
    except (KeyError, TypeError, ValueError) as e:
        raise PolicyFileError(f"policy file {str(path)!r} is incomplete or invalid: {e}") from None
