"""One value-based learner for R stacked runs: target rule x head (SPEC §3).

The paper's four algorithms are four configurations of this one code path:

=============== ============ ========
algorithm        target rule  head
=============== ============ ========
``q``            ``q``        plain
``sarsa``        ``sarsa``    plain
``dueling-q``    ``q``        dueling
``dueling-sarsa`` ``sarsa``   dueling
=============== ============ ========

Targets (computed by the *target* network, a copy of the online network refreshed
every ``target_update`` environment steps):

* Q-learning: y = r + γ · max_a' Q_target(s', a');
* SARSA:      y = r + γ · Q_target(s', a') with a' the action actually taken next;
* terminal transitions: y = r.

Loss (``target_mode``):

* ``"full"`` (default, the implementation): the regression target is the 4-vector
  Q_target(s, ·) with the taken action's entry replaced by y, and the loss is Keras's
  MSE, the mean over the batch *and the 4 outputs* of (Q(s, ·) − target)². So the
  non-taken actions are pulled toward the target network's values, and the gradient
  w.r.t. each output is 2 (Q − target) / (4 · batch).
* ``"masked"`` (the textbook TD loss): mean over the batch of (Q(s, a) − y)²; only the
  taken action's output gets a gradient, 2 (Q(s, a) − y) / batch (4x the per-entry scale
  of ``"full"``; note the clip at 1 and Adam's scale invariance make this mostly moot).

Optimiser: Adam (lr 0.005, β = (0.9, 0.999)), each gradient entry clipped to [−1, 1]
first (Keras ``clipvalue=1``). Adam is elementwise, so one Adam over the stacked
``(R, P)`` parameters is exactly R independent Adams; it runs as one compiled pass that
clips, updates both moments and the weights, with a per-run step count (runs that do
not train on a step keep their state untouched). ``adam_formula="keras"`` (default) is
Keras 2's update, p -= lr·√(1−β₂ᵗ)/(1−β₁ᵗ) · m / (√v + ε) with ε = 1e-7;
``"torch"`` is ``torch.optim.Adam``'s, where ε is added to the bias-corrected √v̂.

Exploration: ε-greedy, ε = ε_min + (ε_max − ε_min)·exp(−decay·episode), updated after
each episode. ``epsilon_schedule="implementation"`` (default): ε_min = 0.01,
ε_max = 1, decay = 0.005 (the authors' code). ``"table"``: the numbers Table I prints
(decay 0.01, minimum 0.005, maximum 1) in the same formula, which reaches its floor
about twice as fast (ε(100) = 0.371 instead of 0.610). (The authors' loop applied
ε(e) from episode e + 1 on, so their episode e ≥ 1 ran with ε(e − 1); we use ε(e) in
episode e, a one-episode shift.)
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from dataclasses import dataclass

import numba
import numpy as np
import torch

from baselines.networks import N_ACTIONS, StackedMLP
from baselines.replay import Batch

ALGOS: dict[str, tuple[str, str]] = {
    "q": ("q", "plain"),
    "sarsa": ("sarsa", "plain"),
    "dueling-q": ("q", "dueling"),
    "dueling-sarsa": ("sarsa", "dueling"),
}
TARGET_RULES = ("q", "sarsa")
HEADS = ("plain", "dueling")
TARGET_MODES = ("full", "masked")
TARGET_UNITS = ("steps", "episodes")
EPSILON_SCHEDULES = {
    # name: (eps_max, eps_min, decay)
    "implementation": (1.0, 0.01, 0.005),
    "table": (1.0, 0.005, 0.01),
}
ADAM_FORMULAS = ("keras", "torch")


@dataclass
class LearnerConfig:
    """Every learner hyperparameter (SPEC §3); defaults are the implementation's."""

    target_rule: str = "q"
    """'q': r + γ max_a' Q_target(s', a');  'sarsa': r + γ Q_target(s', a'), a' stored."""
    head: str = "plain"
    """'plain' MLP or 'dueling' (value and advantage streams, Q = V + A − mean A)."""
    hidden: int = 50
    """Sigmoid units per hidden layer (per stream for the dueling head)."""
    lr: float = 0.005
    """Adam learning rate (Table I: alpha)."""
    adam_beta1: float = 0.9
    """Adam β₁ (Keras default)."""
    adam_beta2: float = 0.999
    """Adam β₂ (Keras default)."""
    adam_eps: float = 1e-7
    """Adam ε (Keras default K.epsilon())."""
    adam_formula: str = "keras"
    """'keras': ε added to √v with the bias correction folded into the step size
    (implementation); 'torch': torch.optim.Adam's placement."""
    clip_value: float = 1.0
    """Each gradient entry is clipped to [−clip, clip] before Adam (Keras clipvalue)."""
    batch_size: int = 32
    """Transitions per minibatch; one minibatch per env step once the buffer holds more."""
    gamma: float = 0.999
    """Discount factor."""
    target_update: int = 20
    """Refresh the target network every this many steps (or episodes, see the unit)."""
    target_update_unit: str = "steps"
    """'steps': environment steps (implementation); 'episodes': the table caption's."""
    target_mode: str = "full"
    """'full': 4-vector target from Q_target(s, ·), MSE over all outputs (implementation);
    'masked': textbook TD loss on the taken action only."""
    epsilon_schedule: str = "implementation"
    """'implementation': ε = 0.01 + 0.99 exp(−0.005 e); 'table': 0.005 + 0.995 exp(−0.01 e)."""
    replay_capacity: int = 20000
    """Replay memory size (Table I)."""
    replay_mode: str = "implementation"
    """'implementation': with demonstrations the buffer is unbounded (never evicts);
    without, a FIFO of replay_capacity. 'bounded': always a FIFO of replay_capacity."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        choices = dict(target_rule=TARGET_RULES, head=HEADS, target_mode=TARGET_MODES,
                       target_update_unit=TARGET_UNITS, epsilon_schedule=tuple(EPSILON_SCHEDULES),
                       adam_formula=ADAM_FORMULAS, replay_mode=("implementation", "bounded"))
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        for name in ("hidden", "batch_size", "target_update", "replay_capacity"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if not 0 <= self.gamma <= 1:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma!r}")
        for name in ("lr", "clip_value", "adam_eps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")

    @classmethod
    def for_algo(cls, algo: str, **changes) -> "LearnerConfig":
        if algo not in ALGOS:
            raise ValueError(f"unknown algorithm {algo!r}; choose from {tuple(ALGOS)}")
        rule, head = ALGOS[algo]
        return cls(target_rule=rule, head=head, **changes)

    @property
    def algo(self) -> str:
        return {v: k for k, v in ALGOS.items()}[(self.target_rule, self.head)]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "LearnerConfig":
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown LearnerConfig field(s): {sorted(unknown)}")
        return cls(**d)

    def epsilon(self, episode) -> np.ndarray | float:
        """ε used during (0-based) episode ``episode`` (scalar or array)."""
        hi, lo, decay = EPSILON_SCHEDULES[self.epsilon_schedule]
        e = np.asarray(episode, dtype=np.float64)
        out = lo + (hi - lo) * np.exp(-decay * e)
        return float(out) if out.ndim == 0 else out


# --------------------------------------------------------------------------------------
# fused, masked Adam over the flat (R, P) parameters
# --------------------------------------------------------------------------------------
@numba.njit(cache=True, fastmath=True, error_model="numpy")
def _adam_kernel(p, g, m, v, mask, step_size, eps, b1, b2, clip):
    R, P = p.shape
    c1 = np.float32(1.0) - b1
    c2 = np.float32(1.0) - b2
    for r in range(R):
        if not mask[r]:
            continue
        a = step_size[r]
        e = eps[r]
        for i in range(P):
            gi = min(max(g[r, i], -clip), clip)
            mi = b1 * m[r, i] + c1 * gi
            vi = b2 * v[r, i] + c2 * gi * gi
            m[r, i] = mi
            v[r, i] = vi
            p[r, i] -= a * mi / (np.sqrt(vi) + e)


@contextlib.contextmanager
def flush_denormals():
    """Treat subnormal floats as zero in this thread (x86 FTZ/DAZ) while training.

    Why: Adam's moments of a weight whose input stopped firing decay geometrically (m by
    0.9, v by 0.999 per update) into the subnormal range, where x86 arithmetic takes a
    microcode assist ~100x slower than normal. By episode 3,000 of a 14x14 run 14 % of m
    and v are subnormal and an iteration takes 3.8x longer (benchmarks/denormals.py). A
    subnormal moment moves its weight by less than float32 resolves, so trajectories
    and weights are unchanged (tests/test_learner.py checks it on a run that makes them).
    """
    torch.set_flush_denormal(True)  # sets the MXCSR bits, which numba kernels honour too
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


class StackedAdam:
    """R independent Adams over the rows of one ``(R, P)`` float32 parameter tensor."""

    def __init__(self, params: torch.Tensor, lr: float, beta1: float = 0.9, beta2: float = 0.999,
                 eps: float = 1e-7, clip_value: float = math.inf, formula: str = "keras"):
        if params.dtype != torch.float32 or not params.is_contiguous():
            raise ValueError("StackedAdam needs a contiguous float32 (R, P) tensor")
        self.params = params
        self.lr, self.beta1, self.beta2, self.eps = lr, beta1, beta2, eps
        self.clip_value, self.formula = clip_value, formula
        self.m = torch.zeros_like(params)
        self.v = torch.zeros_like(params)
        self.t = np.zeros(params.shape[0], np.int64)  # updates done per run
        self._np = (params.numpy(), self.m.numpy(), self.v.numpy())

    def step(self, grad: torch.Tensor, mask: np.ndarray | None = None) -> None:
        """Clip ``grad`` (R, P) and update the rows in ``mask`` (all when None)."""
        R = self.params.shape[0]
        mask = np.ones(R, np.bool_) if mask is None else np.asarray(mask, np.bool_)
        self.t[mask] += 1
        t = np.maximum(self.t, 1).astype(np.float64)
        bc1 = 1.0 - self.beta1 ** t
        sq_bc2 = np.sqrt(1.0 - self.beta2 ** t)
        step_size = (self.lr * sq_bc2 / bc1).astype(np.float32)
        if self.formula == "keras":
            eps = np.full(R, self.eps, np.float32)
        else:  # torch: p -= lr/bc1 * m / (sqrt(v)/sqrt(bc2) + eps)
            eps = (self.eps * sq_bc2).astype(np.float32)
        p, m, v = self._np
        _adam_kernel(p, grad.numpy(), m, v, mask, step_size, eps, np.float32(self.beta1),
                     np.float32(self.beta2), np.float32(self.clip_value))

    def state_dict(self) -> dict:
        return dict(m=self.m.clone(), v=self.v.clone(), t=self.t.copy())

    def load_state_dict(self, d: dict) -> None:
        self.m.copy_(d["m"])
        self.v.copy_(d["v"])
        self.t[:] = np.asarray(d["t"])


# --------------------------------------------------------------------------------------
# the learner
# --------------------------------------------------------------------------------------
class StackedLearner:
    """Online + target networks, Adam and the TD targets for R stacked runs."""

    def __init__(self, config: LearnerConfig, n_runs: int, n_inputs: int,
                 init_seeds: list | None = None, params: torch.Tensor | None = None):
        self.config = config
        self.n_runs, self.n_inputs = n_runs, n_inputs
        self.net = StackedMLP(n_runs, n_inputs, hidden=config.hidden, n_actions=N_ACTIONS,
                              dueling=config.head == "dueling")
        if params is None:
            if init_seeds is None:
                init_seeds = list(range(n_runs))
            gens = [torch.Generator().manual_seed(_torch_seed(s)) for s in init_seeds]
            params = self.net.init_glorot(gens)
        self.online = params.contiguous().clone()
        self.target = self.online.clone()
        self.grad = torch.zeros_like(self.online)
        self.adam = StackedAdam(self.online, config.lr, config.adam_beta1, config.adam_beta2,
                                config.adam_eps, config.clip_value, config.adam_formula)
        self.target_refreshes = np.zeros(n_runs, np.int64)

    # -- acting ----------------------------------------------------------------------------
    def greedy(self, x: torch.Tensor) -> np.ndarray:
        """Greedy actions ``(R, B)`` for float inputs ``(R, B, in)`` (first max on ties)."""
        return self.net.q_values(self.online, x).argmax(dim=2).numpy()

    # -- learning --------------------------------------------------------------------------
    def td_targets(self, batch: Batch,
                   target: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(y (R, m), Q_target(s, ·) (R, m, A) or None) for a gathered batch; ``target``:
        the target parameters of the batch's runs (default: all of them)."""
        cfg = self.config
        m = batch.size
        target = self.target if target is None else target
        if cfg.target_mode == "full":
            qt = self.net.q_values(target, batch.x)  # s and s' in one pass
            qt_s, qt_s2 = qt[:, :m], qt[:, m:]
        else:
            qt_s, qt_s2 = None, self.net.q_values(target, batch.s2)
        if cfg.target_rule == "q":
            boot = qt_s2.amax(dim=2)
        else:
            boot = qt_s2.gather(2, batch.a2.unsqueeze(2)).squeeze(2)
        y = torch.addcmul(batch.r, batch.nd, boot, value=cfg.gamma)  # nd = 1 - done
        return y, qt_s

    def loss_grad_q(self, q: torch.Tensor, y: torch.Tensor, qt_s: torch.Tensor | None,
                    a: torch.Tensor) -> torch.Tensor:
        """dLoss/dQ (R, m, A) for online Q-values ``q`` and targets (see the module doc)."""
        m, A = q.shape[1], q.shape[2]
        ai = a.unsqueeze(2)
        if self.config.target_mode == "full":
            full = qt_s.clone()
            full.scatter_(2, ai, y.unsqueeze(2))
            return (q - full).mul_(2.0 / (m * A))
        diff = (q.gather(2, ai).squeeze(2) - y).mul_(2.0 / m)
        return torch.zeros_like(q).scatter_(2, ai, diff.unsqueeze(2))

    def update(self, batch: Batch, mask: np.ndarray) -> None:
        """One minibatch step for the runs in ``mask`` (other runs are left untouched).

        The gradient is computed only over :func:`run_segments` of the stack, so runs
        that have finished (or not started) training cost nothing: at the end of a
        setting a few slow seeds otherwise pay for all R. Each segment is a *view* of
        the stacked tensors, and a batched product over a view of two or more runs
        rounds exactly as over the whole stack (``tests/test_learner.py`` checks this
        bit for bit), so the results are those of the full computation.
        """
        for lo, hi in run_segments(mask):
            rows = slice(lo, hi)
            online, part = self.online[rows], batch.rows(lo, hi)
            y, qt_s = self.td_targets(part, self.target[rows])
            q, cache = self.net.forward(online, part.s)
            gq = self.loss_grad_q(q, y, qt_s, part.a)
            self.net.backward(online, cache, gq, out=self.grad[rows])
        self.adam.step(self.grad, mask)

    def refresh_target(self, mask: np.ndarray | None = None) -> None:
        """Copy the online weights of the runs in ``mask`` (all when None) to the target."""
        if mask is None or mask.all():
            self.target.copy_(self.online)
            self.target_refreshes += 1
        elif mask.any():
            idx = torch.from_numpy(np.flatnonzero(mask))
            self.target[idx] = self.online[idx]
            self.target_refreshes[mask] += 1

    # -- state -----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return dict(online=self.online.clone(), target=self.target.clone(),
                    adam=self.adam.state_dict(), target_refreshes=self.target_refreshes.copy())

    def load_state_dict(self, d: dict) -> None:
        self.online.copy_(d["online"])
        self.target.copy_(d["target"])
        self.adam.load_state_dict(d["adam"])
        self.target_refreshes[:] = np.asarray(d["target_refreshes"])


# one more torch call sequence costs about as much as two more runs in a call (measured
# with benchmarks/train_speed.py): beyond that, a split is not worth it
_SEGMENT_COST_IN_RUNS = 2


def run_segments(mask: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous ranges ``[lo, hi)`` of runs that cover every run in ``mask``.

    Each range holds at least two runs: torch computes a batch of one with other
    kernels for the dueling head, which round differently (a range of two or more rounds
    as the whole stack does). Ranges cost a fixed overhead each, so the whole stack is
    returned when the split would not be cheaper.
    """
    mask = np.asarray(mask, np.bool_)
    R = len(mask)
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return []
    if len(idx) == R or R <= 2:
        return [(0, R)]
    runs_of_active: list[list[int]] = []
    for i in map(int, idx):
        if runs_of_active and i == runs_of_active[-1][1]:
            runs_of_active[-1][1] = i + 1
        else:
            runs_of_active.append([i, i + 1])
    segments: list[list[int]] = []
    for lo, hi in runs_of_active:
        if hi - lo == 1:  # widen a lone run by a neighbour (its rows are computed, unused)
            lo, hi = (lo, hi + 1) if hi < R else (lo - 1, hi)
        if segments and lo - segments[-1][1] <= _SEGMENT_COST_IN_RUNS:  # bridging is cheaper
            segments[-1][1] = max(segments[-1][1], hi)
        else:
            segments.append([lo, hi])
    cost = sum(hi - lo for lo, hi in segments) + _SEGMENT_COST_IN_RUNS * (len(segments) - 1)
    if cost >= R:
        return [(0, R)]
    return [(lo, hi) for lo, hi in segments]


def whole_stack(mask: np.ndarray) -> list[tuple[int, int]]:
    """The segmentation before :func:`run_segments`: every run computed (or none). Kept
    as the reference that tests and ``benchmarks/train_speed.py`` compare against."""
    return [(0, len(mask))] if np.any(mask) else []


def _torch_seed(seed_words) -> int:
    ss = np.random.SeedSequence(seed_words)
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))
