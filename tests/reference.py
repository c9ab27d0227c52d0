"""Reference implementations the tests (and the benchmarks) compare the library with.

Not part of the library: plain autograd networks, the whole-stack segmentation of the
learner's update, and a replay buffer's contents unpacked.
"""

from __future__ import annotations

import numpy as np
import torch

from baselines.learning.networks import StackedMLP
from baselines.learning.replay import Batch, StackedReplay


def replay_contents(replay: StackedReplay, run: int) -> dict[str, np.ndarray]:
    """Run ``run``'s transitions, oldest first, unpacked."""
    slots = replay.logical_slots(run)
    unpack = lambda b: np.unpackbits(b, axis=-1)[:, :replay.obs_dim]  # noqa: E731
    return dict(obs=unpack(replay.s[run, slots]), actions=replay.a[run, slots].copy(),
                rewards=replay.r[run, slots].copy(), next_obs=unpack(replay.s2[run, slots]),
                next_actions=replay.a2[run, slots].copy(), dones=replay.done[run, slots].copy())


def whole_stack(mask: np.ndarray) -> list[tuple[int, int]]:
    """Every run computed (or none): the segmentation that
    :func:`baselines.learning.learner.run_segments` must round exactly as."""
    return [(0, len(mask))] if np.any(mask) else []


def reference_module(net: StackedMLP, params_row: torch.Tensor) -> torch.nn.Module:
    """A plain ``nn.Module`` computing run ``params_row``'s network with autograd.

    The gradient check's and the speed benchmark's reference. ``params_row`` is one row ``(P,)`` of a parameter tensor; it is copied.
    """
    v = net.views(params_row.detach().reshape(1, -1).clone())
    D, H, A = net.n_inputs, net.hidden, net.n_actions

    class _Ref(torch.nn.Module):
        def __init__(self):
            super().__init__()
            if net.dueling:
                self.v1 = torch.nn.Linear(D, H)
                self.a1 = torch.nn.Linear(D, H)
                self.v2 = torch.nn.Linear(H, 1)
                self.a2 = torch.nn.Linear(H, A)
                with torch.no_grad():
                    self.v1.weight.copy_(v["W1"][0, :, :H].T)
                    self.v1.bias.copy_(v["b1"][0, 0, :H])
                    self.a1.weight.copy_(v["W1"][0, :, H:].T)
                    self.a1.bias.copy_(v["b1"][0, 0, H:])
                    self.v2.weight.copy_(v["Wv"][0].T)
                    self.v2.bias.copy_(v["bv"][0, 0])
                    self.a2.weight.copy_(v["Wa"][0].T)
                    self.a2.bias.copy_(v["ba"][0, 0])
            else:
                self.l1 = torch.nn.Linear(D, H)
                self.l2 = torch.nn.Linear(H, A)
                with torch.no_grad():
                    self.l1.weight.copy_(v["W1"][0].T)
                    self.l1.bias.copy_(v["b1"][0, 0])
                    self.l2.weight.copy_(v["W2"][0].T)
                    self.l2.bias.copy_(v["b2"][0, 0])

        def forward(self, x):
            if net.dueling:
                val = self.v2(torch.sigmoid(self.v1(x)))
                adv = self.a2(torch.sigmoid(self.a1(x)))
                return val + adv - adv.mean(dim=-1, keepdim=True)
            return self.l2(torch.sigmoid(self.l1(x)))

        def flat_grad(self) -> torch.Tensor:
            """The parameters' ``.grad`` in :class:`StackedMLP`'s layout, shape (P,)."""
            out = net.zeros(1)
            g = net.views(out)
            if net.dueling:
                g["W1"][0, :, :H] = self.v1.weight.grad.T
                g["b1"][0, 0, :H] = self.v1.bias.grad
                g["W1"][0, :, H:] = self.a1.weight.grad.T
                g["b1"][0, 0, H:] = self.a1.bias.grad
                g["Wv"][0] = self.v2.weight.grad.T
                g["bv"][0, 0] = self.v2.bias.grad
                g["Wa"][0] = self.a2.weight.grad.T
                g["ba"][0, 0] = self.a2.bias.grad
            else:
                g["W1"][0] = self.l1.weight.grad.T
                g["b1"][0, 0] = self.l1.bias.grad
                g["W2"][0] = self.l2.weight.grad.T
                g["b2"][0, 0] = self.l2.bias.grad
            return out[0]

    return _Ref()


def random_batch(R: int, m: int, D: int, seed: int) -> Batch:
    """A minibatch of m transitions per run for R runs: sparse binary inputs (a fifth on),
    the env's rewards, a fifth terminal, random actions."""
    rng = np.random.default_rng(seed)
    b = Batch(R, m, D)
    b.x_np[:] = rng.random(b.x_np.shape) < 0.2
    b.r_np[:] = rng.choice([-1.0, 1000.0, -1000.0], size=(R, m))
    b.nd_np[:] = rng.random((R, m)) >= 0.2
    b.a_np[:] = rng.integers(0, 4, (R, m))
    b.a2_np[:] = rng.integers(0, 4, (R, m))
    return b
