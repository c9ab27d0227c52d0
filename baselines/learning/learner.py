"""One value-based learner for R stacked runs: target rule x head.

The paper's four algorithms are four configurations of this one code path:

=============== ============ ========
algorithm        target rule  head
=============== ============ ========
``q``            ``q``        plain
``sarsa``        ``sarsa``    plain
``dueling-q``    ``q``        dueling
``dueling-sarsa`` ``sarsa``   dueling
=============== ============ ========

The value network is ``config.net``'s: the paper's MLP
(:mod:`baselines.learning.networks`) or a small CNN (:mod:`baselines.learning.cnn`);
both keep a run's parameters in one row of a flat ``(R, P)`` tensor and hand back a
flat gradient, so everything below is the same for either.

Targets (computed by the *target* network, a copy of the online network refreshed
every ``target_update`` environment steps):

* Q-learning: y = r + γ · max_a' Q_target(s', a');
* SARSA:      y = r + γ · Q_target(s', a') with a' the action actually taken next;
* terminal transitions: y = r.

With ``action_mask`` (:mod:`baselines.learning.masks`) Q-learning's max runs over the
moves allowed in s' (the replay keeps s' mask), and acting takes the best allowed move;
SARSA's a' is drawn among the allowed moves, so its target reads an allowed move as it is.

``double_q=True`` (Q-learning only; van Hasselt et al. 2016): y = r + γ Q_target(s', a*)
with a* = argmax_a' Q_online(s', a') (first max on ties; over the allowed moves under
``action_mask``), one more online pass over s'.

``n_step`` = n > 1: the replay's transitions span j <= n env steps
(:mod:`baselines.learning.replay`, "n-step transitions"; r is then their discounted
reward sum), and y = r + (1 − done) γ^j boot(s', a'), γ^j rounded to float32 once from
float64. At n = 1 the target is computed as it always was (one fused ``addcmul``).

Loss (``target_mode``):

* ``"full"`` (default, the implementation): the regression target is the 4-vector
  Q_target(s, ·) with the taken action's entry replaced by y, and the loss is Keras's
  MSE, the mean over the batch *and the 4 outputs* of (Q(s, ·) − target)². So the
  non-taken actions are pulled toward the target network's values, and the gradient
  w.r.t. each output is 2 (Q − target) / (4 · batch).
* ``"masked"`` (the textbook TD loss): mean over the batch of (Q(s, a) − y)²; only the
  taken action's output gets a gradient, 2 (Q(s, a) − y) / batch (4x the per-entry scale
  of ``"full"``; note the clip at 1 and Adam's scale invariance make this mostly moot).

``loss="huber"`` puts Huber's loss with δ = 1, h(e) = e²/2 for |e| <= 1 and |e| − 1/2
beyond (torch's ``huber_loss``), in place of the square e², in every mode, with the same
means: ``"full"``: 1/(A m) Σ h(Q − target), gradient clamp(Q − target, −1, 1) / (A m) on
every output; ``"masked"``: 1/m Σ h(Q(s, a) − y), gradient clamp(Q(s, a) − y, −1, 1) / m
on the taken action; VDN (below): 1/(A m) Σ_b h(Q_tot,b − y_b), gradient
clamp(Q_tot − y, −1, 1) / (A m) on each living bulldozer's taken action. (Within the
unit interval that is half the MSE's gradient 2e, as h is half the square there.)

VDN (``mixer="vdn"``, k bulldozers sharing the net; Sunehag et al. 2018): a minibatch
holds m *joint* transitions, each with the K bulldozers' rows, the team reward r, done,
and two alive masks (alive_i: bulldozer i's step, alive at its start; alive2_i: still
playing in s', i.e. alive after it and the episode not over). The team's value is
Q_tot = Σ_i alive_i · Q(o_i, a_i), its target
y = r + γ (1 − done) Σ_i alive2_i · boot_i, with boot_i the target rule on bulldozer
i's Q_target(o'_i, ·) (max, or the a'_i it takes next), so a bulldozer that died on the
step adds nothing to the next-state sum and one dead before adds to neither. The loss is
1/(A m) Σ_b (Q_tot,b − y_b)²: the Keras full-vector MSE's scale 1/(A m), with the team's
TD error on the taken actions and none on the others (the non-taken entries of the
independent learner's target vector have no team counterpart). Its gradient w.r.t. row
(b, i) is 2 (Q_tot,b − y_b) / (A m) on a_i for a living i, 0 elsewhere, and goes
through the net's own backward pass over the mK rows. ``target_mode="masked"`` is
refused with VDN (:class:`LearnerConfig`): it would only rescale that loss by A.

DQfD's large-margin loss (``demo_margin_weight`` λ > 0, ``demo_margin`` l; Hester et al.
2018): J = J_TD + λ J_E with, over the m transitions of a minibatch,
J_E = 1/m Σ_b demo_b (max_a [Q(s_b, a) + l·[a ≠ a_E,b]] − Q(s_b, a_E,b)), a_E the stored
(demonstrator's) action and demo_b whether transition b is a demonstration (the batch's
``demo`` flags, :class:`~baselines.learning.replay.Batch`); own transitions add nothing.
Its gradient: +λ/m on the action argmax_a Q + l·[a ≠ a_E] (first max on ties) and −λ/m on
a_E, which cancel where the two coincide. The max runs over all moves, masked or not
(DQfD's form): a demonstrator's moves are moves the env allowed, and pushing a masked
move's Q below Q(s, a_E) − l changes no allowed choice. VDN: J_E sums that hinge over the
living bulldozers of a demonstration joint transition (alive_i, a_E,i their actions),
scaled 1/m per joint transition like the team's TD loss.

Optimiser: Adam (lr 0.005, β = (0.9, 0.999), ε = 1e-7), each gradient entry clipped to
[−1, 1] first (Keras ``clipvalue=1``), one fused pass over the stack
(:mod:`baselines.learning.adam`).

Exploration: ε-greedy, ε = ε_min + (ε_max − ε_min)·exp(−decay·episode), updated after
each episode. ``epsilon_schedule="implementation"`` (default): ε_min = 0.01,
ε_max = 1, decay = 0.005 (the authors' code). ``"table"``: the numbers Table I prints
(decay 0.01, minimum 0.005, maximum 1) in the same formula, which reaches its floor
about twice as fast (ε(100) = 0.371 instead of 0.610). The authors' loop applied ε(e)
from episode e + 1 on, so their episode e ≥ 1 ran with ε(e − 1); here episode e runs
with ε(e), a one-episode shift.
"""

from __future__ import annotations

import numpy as np
import torch

from baselines.learning.adam import StackedAdam
from baselines.learning.cnn import StackedCNN
from baselines.learning.cnn_flat import StackedCNNFlat
from baselines.learning.config import LearnerConfig
from baselines.learning.masks import masked_argmax, masked_max
from baselines.learning.networks import StackedMLP
from baselines.learning.replay import Batch
from ffire_marl.core import N_ACTIONS
from ffire_marl.rng import derive_seed


NET_NAMES = {"mlp": "an MLP", "cnn": "a CNN", "cnn-flat": "a CNN-flat"}


class LearnerStateError(ValueError):
    """A saved learner state that does not fit this learner (another network)."""


def build_net(config: LearnerConfig, n_runs: int, n_inputs: int,
              n_planes: int | None = None) -> StackedMLP | StackedCNN | StackedCNNFlat:
    """The stacked value network ``config.net`` names, for ``n_inputs`` = C·S·S inputs
    (the CNNs need C, ``n_planes``, to see the planes in them)."""
    dueling = config.head == "dueling"
    if config.net in ("cnn", "cnn-flat") and n_planes is None:
        raise ValueError(f"the {config.net!r} net needs the number of observation planes "
                         "(n_planes)")
    if config.net == "cnn":
        return StackedCNN(n_runs, n_planes, N_ACTIONS, dueling=dueling, n_inputs=n_inputs)
    if config.net == "cnn-flat":
        return StackedCNNFlat(n_runs, n_planes, n_inputs, hidden=config.hidden,
                              n_actions=N_ACTIONS, dueling=dueling)
    return StackedMLP(n_runs, n_inputs, hidden=config.hidden, n_actions=N_ACTIONS,
                      dueling=dueling, activation=config.activation,
                      hidden_layers=config.hidden_layers)


class StackedLearner:
    """Online + target networks, Adam and the TD targets for R stacked runs."""

    def __init__(self, config: LearnerConfig, n_runs: int, n_inputs: int,
                 init_seeds: list | None = None, params: torch.Tensor | None = None,
                 n_planes: int | None = None):
        """``n_planes``: the observation planes C in the ``n_inputs`` = C·N·N inputs
        (needed by the CNN only)."""
        self.config = config
        self.n_runs, self.n_inputs = n_runs, n_inputs
        self.net = build_net(config, n_runs, n_inputs, n_planes)
        if params is None:
            if init_seeds is None:
                init_seeds = list(range(n_runs))
            gens = [torch.Generator().manual_seed(derive_seed(s, bits=63)) for s in init_seeds]
            params = self.net.init_glorot(gens)
        self.online = params.contiguous().clone()
        self.target = self.online.clone()
        self.grad = torch.zeros_like(self.online)
        self.adam = StackedAdam(self.online, config.lr, config.adam_beta1, config.adam_beta2,
                                config.adam_eps, config.clip_value, config.adam_formula)
        self.target_refreshes = np.zeros(n_runs, np.int64)

    # -- acting ----------------------------------------------------------------------------
    def greedy(self, x: torch.Tensor, masks: torch.Tensor | None = None) -> np.ndarray:
        """Greedy actions ``(R, B)`` for float inputs ``(R, B, in)`` (first max on ties),
        the best allowed one under action ``masks`` ``(R, B, A)`` when given."""
        q = self.net.q_values(self.online, x)
        return (q.argmax(dim=2) if masks is None else masked_argmax(q, masks)).numpy()

    # -- learning --------------------------------------------------------------------------
    def td_targets(self, batch: Batch, target: torch.Tensor | None = None,
                   online: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(y (R, m), Q_target(s, ·) (R, m, A) or None) for a gathered batch; ``target``
        and ``online`` (double Q's): the parameters of the batch's runs (default: all)."""
        cfg = self.config
        m = batch.size
        target = self.target if target is None else target
        if cfg.target_mode == "full":
            qt = self.net.q_values(target, batch.x)  # s and s' in one pass
            qt_s, qt_s2 = qt[:, :m], qt[:, m:]
        else:
            qt_s, qt_s2 = None, self.net.q_values(target, batch.s2)
        boot = self._bootstrap(qt_s2, batch.a2, batch.m2, self._online_s2(batch, online))
        return self._discounted(batch, boot), qt_s

    def _online_s2(self, batch: Batch, online: torch.Tensor | None) -> torch.Tensor | None:
        """Q_online(s', ·), double Q's choice of the s' action (None without double Q)."""
        if not self.config.double_q:
            return None
        return self.net.q_values(self.online if online is None else online, batch.s2)

    def _bootstrap(self, qt_s2: torch.Tensor, a2: torch.Tensor, m2: torch.Tensor | None = None,
                   qo_s2: torch.Tensor | None = None) -> torch.Tensor:
        """The target rule on Q_target(s', ·) (R, n, A): max_a' (Q; over the moves s'
        mask ``m2`` allows, when given) or the stored a' (SARSA). Double Q (``qo_s2``,
        Q_online(s', ·)): Q_target at the online net's best (allowed) a'."""
        if self.config.target_rule == "q":
            if qo_s2 is not None:
                best = qo_s2.argmax(dim=2) if m2 is None else masked_argmax(qo_s2, m2)
                return qt_s2.gather(2, best.unsqueeze(2)).squeeze(2)
            return qt_s2.amax(dim=2) if m2 is None else masked_max(qt_s2, m2)
        return qt_s2.gather(2, a2.unsqueeze(2)).squeeze(2)

    def _discounted(self, batch: Batch, boot: torch.Tensor) -> torch.Tensor:
        """y = r + (1 − done) γ^j boot (R, m): j = 1, or an n-step transition's j."""
        gamma = self.config.gamma
        if self.config.n_step == 1:
            return torch.addcmul(batch.r, batch.nd, boot, value=gamma)  # nd = 1 - done
        if batch.boot_steps is None:
            raise ValueError(f"n_step={self.config.n_step} needs a batch with each "
                             "transition's bootstrap distance (Batch(n_step=n), drawn from "
                             "a StackedReplay(n_step=n))")
        powers = torch.tensor([gamma ** j for j in range(self.config.n_step + 1)],
                              dtype=torch.float32)  # γ^j in float64, rounded once
        return torch.addcmul(batch.r, batch.nd * powers[batch.boot_steps], boot)

    def vdn_targets(self, batch: Batch, target: torch.Tensor | None = None,
                    online: torch.Tensor | None = None) -> torch.Tensor:
        """The team's y (R, m) for m joint transitions of K bulldozers (module doc):
        r + γ^j (1 − done) Σ_i alive2_i · boot_i, boot_i the target rule on bulldozer i's
        Q_target(o'_i, ·) (j = 1 but for n-step transitions)."""
        target = self.target if target is None else target
        boot = self._bootstrap(self.net.q_values(target, batch.s2), batch.a2,
                               batch.m2, self._online_s2(batch, online))  # (R, mK)
        team = (boot * batch.alive2).view(-1, batch.size, batch.agents).sum(dim=2)
        return self._discounted(batch, team)

    @staticmethod
    def vdn_q_tot(q: torch.Tensor, a: torch.Tensor, alive: torch.Tensor, m: int,
                  agents: int) -> torch.Tensor:
        """Q_tot (R, m) = Σ_i alive_i · Q(o_i, a_i) from the per-bulldozer rows
        ``q`` (R, m·agents, A)."""
        qa = q.gather(2, a.unsqueeze(2)).squeeze(2)
        return (qa * alive).view(-1, m, agents).sum(dim=2)

    def vdn_grad_q(self, q: torch.Tensor, y: torch.Tensor, a: torch.Tensor,
                   alive: torch.Tensor, agents: int) -> torch.Tensor:
        """dLoss/dQ (R, m·agents, A) of the VDN loss 1/(A m) Σ_b ℓ(Q_tot,b − y_b): the
        team's ℓ'(Q_tot − y) / (A m) on each living bulldozer's taken action, 0 elsewhere."""
        m, A = y.shape[1], q.shape[2]
        delta = self._td_grad(self.vdn_q_tot(q, a, alive, m, agents) - y, m * A)
        per_row = (delta.unsqueeze(2) * alive.view(-1, m, agents)).view(-1, m * agents, 1)
        return torch.zeros_like(q).scatter_(2, a.unsqueeze(2), per_row)

    def loss_grad_q(self, q: torch.Tensor, y: torch.Tensor, qt_s: torch.Tensor | None,
                    a: torch.Tensor) -> torch.Tensor:
        """dLoss/dQ (R, m, A) for online Q-values ``q`` and targets (see the module doc)."""
        m, A = q.shape[1], q.shape[2]
        ai = a.unsqueeze(2)
        if self.config.target_mode == "full":
            full = qt_s.clone()
            full.scatter_(2, ai, y.unsqueeze(2))
            return self._td_grad(q - full, m * A)
        diff = self._td_grad(q.gather(2, ai).squeeze(2) - y, m)
        return torch.zeros_like(q).scatter_(2, ai, diff.unsqueeze(2))

    def _td_grad(self, error: torch.Tensor, n: int) -> torch.Tensor:
        """ℓ'(error) / n in place: 2 error / n (MSE), clamp(error, −1, 1) / n (Huber)."""
        if self.config.loss == "huber":
            return error.clamp_(-1.0, 1.0).mul_(1.0 / n)
        return error.mul_(2.0 / n)

    def margin_grad_q(self, q: torch.Tensor, a: torch.Tensor, demo: torch.Tensor,
                      alive: torch.Tensor | None = None) -> torch.Tensor:
        """dλJ_E/dQ (R, n, A) of DQfD's large-margin loss (module doc) on the rows of
        ``q`` whose transition is a demonstration (``demo`` (R, m); VDN: n = mK rows,
        each living bulldozer's, ``alive`` (R, mK)): +λ/m on argmax_a Q + l·[a ≠ a_E],
        −λ/m on a_E = ``a`` (nothing where they coincide)."""
        cfg = self.config
        m = demo.shape[1]
        ai = a.unsqueeze(2)
        weight = demo.to(q.dtype).mul_(cfg.demo_margin_weight / m)
        if alive is not None:  # one weight per bulldozer row, the living ones'
            weight = weight.repeat_interleave(q.shape[1] // m, dim=1).mul_(alive)
        margins = torch.full_like(q, cfg.demo_margin).scatter_(2, ai, 0.0)
        best = (q + margins).argmax(dim=2, keepdim=True)
        w = weight.unsqueeze(2)
        return torch.zeros_like(q).scatter_add_(2, best, w).scatter_add_(2, ai, -w)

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
            online = self.online[rows]
            gq, cache = self._grad_q(online, self.target[rows], batch.rows(lo, hi))
            self.net.backward(online, cache, gq, out=self.grad[rows])
        self.adam.step(self.grad, mask)

    def _grad_q(self, online: torch.Tensor, target: torch.Tensor, part: Batch):
        """(dLoss/dQ on the batch's states s, the forward cache for the backward pass) of
        runs ``part`` with parameters ``online`` and ``target``: the TD loss, and DQfD's
        large-margin loss when ``demo_margin_weight`` > 0."""
        vdn = self.config.mixer == "vdn"
        if vdn:  # the net's rows are the bulldozers; only dLoss/dQ is the team's
            y = self.vdn_targets(part, target, online)
            q, cache = self.net.forward(online, part.s)
            gq = self.vdn_grad_q(q, y, part.a, part.alive, part.agents)
        else:
            y, qt_s = self.td_targets(part, target, online)
            q, cache = self.net.forward(online, part.s)
            gq = self.loss_grad_q(q, y, qt_s, part.a)
        if self.config.demo_margin_weight > 0:
            if part.demo is None:
                raise ValueError("demo_margin_weight > 0 needs a batch that knows its "
                                 "demonstration rows (Batch(demo_flags=True))")
            gq += self.margin_grad_q(q, part.a, part.demo, part.alive if vdn else None)
        return gq, cache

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
        return dict(net=self.config.net, online=self.online.clone(), target=self.target.clone(),
                    adam=self.adam.state_dict(), target_refreshes=self.target_refreshes.copy())

    def load_state_dict(self, d: dict) -> None:
        """Restore a :meth:`state_dict`; LearnerStateError if it holds another network."""
        saved, mine = str(d.get("net", "mlp")), self.config.net  # states before the CNN: MLPs
        if saved != mine:
            raise LearnerStateError(
                f"{NET_NAMES.get(saved, f'a {saved!r}')} checkpoint cannot be loaded as "
                f"{NET_NAMES[mine]} (the checkpoint's net is {saved!r}, this learner's {mine!r})")
        shape = tuple(torch.as_tensor(d["online"]).shape)
        if shape != tuple(self.online.shape):
            raise LearnerStateError(f"the saved {saved.upper()} parameters have shape {shape}, "
                                    f"this learner's {tuple(self.online.shape)}")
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
