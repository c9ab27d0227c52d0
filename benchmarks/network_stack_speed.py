"""The stacked value nets against a loop over plain nn.Modules: forward + backward.

Prints, never asserts. Measures, in this process with 1 torch thread, one forward and
backward pass of a minibatch of 64 for each of R = 10 runs:

* stacked: the learner's net (all R runs in one ``(R, P)`` tensor: ``forward`` then
  ``backward`` into the flat gradient);
* loop: R ordinary ``torch.nn.Sequential`` copies of the same layers (the tests'
  reference modules), one after the other, autograd (``.backward()``) into each copy's
  ``.grad``;

for the ReLU MLP (2 x 256 hidden, on a 14x14 grid's 8 planes: 1,568 inputs) and for the
CNN-flat (``--net cnn-flat``, C = 9 planes, dense layer of 256, image sides S = 7, 13
and 27: view radius 3, 6 and 13), plain heads. Both sides run alternately, best of
``--rounds``: on a shared machine the load changes over seconds. The ratio is the
loop's time over the stacked one's (> 1: stacking is faster).

    python benchmarks/network_stack_speed.py [--runs 10] [--batch 64] [--hidden 256]
                                             [--seconds 0.4] [--rounds 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from baselines.learning.cnn_flat import StackedCNNFlat
from baselines.learning.networks import StackedMLP

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_networks_modern import reference_cnn_flat, reference_mlp  # noqa: E402


def _calls_per_s(one, seconds: float) -> float:
    """Calls of ``one`` per second over ``seconds`` (after 1 warm-up call, at least 2)."""
    one()
    n, t0 = 0, time.perf_counter()
    while n < 2 or time.perf_counter() - t0 < seconds:
        one()
        n += 1
    return n / (time.perf_counter() - t0)


def stacked_and_loop(net, reference, image_shape: tuple[int, ...], R: int, B: int,
                     seconds: float, rounds: int) -> tuple[float, float]:
    """(stacked, loop) seconds per forward + backward of all R runs."""
    params = net.init_glorot([torch.Generator().manual_seed(r) for r in range(R)])
    g = torch.Generator().manual_seed(0)
    x = (torch.rand(R, B, net.n_inputs, generator=g) < 0.2).float()
    grad_q = torch.randn(R, B, net.n_actions, generator=g)
    grad = net.zeros()

    def stacked():
        q, cache = net.forward(params, x)
        net.backward(params, cache, grad_q, out=grad)

    modules = []
    for r in range(R):
        ref = reference(net, params[r])
        modules.append(torch.nn.Sequential(*ref.trunk, ref.head))
    images = [x[r].view(B, *image_shape) for r in range(R)]

    def loop():
        for module, xr, gr in zip(modules, images, grad_q):
            module.zero_grad(set_to_none=True)
            module(xr).backward(gr)

    best = [0.0, 0.0]
    for _ in range(rounds):
        best[0] = max(best[0], _calls_per_s(stacked, seconds))
        best[1] = max(best[1], _calls_per_s(loop, seconds))
    return 1.0 / best[0], 1.0 / best[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10, help="stacked runs R")
    ap.add_argument("--batch", type=int, default=64, help="minibatch per run")
    ap.add_argument("--hidden", type=int, default=256, help="hidden units (MLP, CNN-flat's dense)")
    ap.add_argument("--seconds", type=float, default=0.4, help="time per measurement")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds, best of each")
    args = ap.parse_args()
    torch.set_num_threads(1)
    R, B, H = args.runs, args.batch, args.hidden
    print(f"network_stack_speed: R={R} runs, minibatch {B} per run, forward + backward, "
          f"1 torch thread, best of {args.rounds} alternating rounds")
    C, N = 8, 14
    cases = [(f"ReLU MLP 2x{H}, {C}x{N}x{N} inputs",
              StackedMLP(R, C * N * N, hidden=H, activation="relu", hidden_layers=2),
              reference_mlp, (C * N * N,))]
    for S in (7, 13, 27):
        net = StackedCNNFlat(R, 9, 9 * S * S, hidden=H)
        cases.append((f"CNN-flat C=9 S={S:<2d} ({net.n_params:,} params/run)", net,
                      reference_cnn_flat, (9, S, S)))
    for name, net, reference, shape in cases:
        stacked, loop = stacked_and_loop(net, reference, shape, R, B, args.seconds, args.rounds)
        print(f"  {name:42s} stacked {stacked * 1e3:8.2f} ms   loop of {R} nn.Sequential "
              f"{loop * 1e3:8.2f} ms   loop/stacked {loop / stacked:5.2f}")


if __name__ == "__main__":
    main()
