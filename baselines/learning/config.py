"""Every learner hyperparameter in one dataclass, and the four algorithms by name.

The defaults are the authors' implementation; each point where the paper's text (or
its Table I) says otherwise is a named option. ``docs/baselines.md`` lists them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

ALGOS: dict[str, tuple[str, str]] = {
    "q": ("q", "plain"),
    "sarsa": ("sarsa", "plain"),
    "dueling-q": ("q", "dueling"),
    "dueling-sarsa": ("sarsa", "dueling"),
}
TARGET_RULES = ("q", "sarsa")
HEADS = ("plain", "dueling")
NETS = ("mlp", "cnn", "cnn-flat")
ACTIVATIONS = ("sigmoid", "relu")
LOSSES = ("mse", "huber")
TARGET_MODES = ("full", "masked")
TARGET_UNITS = ("steps", "episodes")
EPSILON_SCHEDULES = {
    # name: (eps_max, eps_min, decay)
    "implementation": (1.0, 0.01, 0.005),
    "table": (1.0, 0.005, 0.01),
    # per env step, linear: ε falls from eps_max to eps_min over epsilon_decay_steps
    # env steps of the run, then stays (CleanRL's and SB3's DQN); decay is unused
    "linear-steps": (1.0, 0.05, 0.0),
}
ADAM_FORMULAS = ("keras", "torch")
REPLAY_MODES = ("implementation", "bounded", "demos-kept")
MIXERS = ("none", "vdn")


@dataclass
class LearnerConfig:
    """Every learner hyperparameter; the defaults are the implementation's."""

    target_rule: str = "q"
    """'q': r + γ max_a' Q_target(s', a');  'sarsa': r + γ Q_target(s', a'), a' stored."""
    head: str = "plain"
    """'plain' MLP or 'dueling' (value and advantage streams, Q = V + A − mean A)."""
    net: str = "mlp"
    """'mlp': the paper's MLP; 'cnn': two 3x3 convolutions, global average pooling, then
    the head (baselines/learning/cnn.py)."""
    hidden: int = 50
    """Units per hidden layer of the MLP (per stream for the dueling head); the width of
    the CNN-flat's dense layer."""
    activation: str = "sigmoid"
    """The MLP's hidden units: 'sigmoid' (the paper's) or 'relu'."""
    hidden_layers: int = 1
    """The MLP's hidden layers, each ``hidden`` wide. Dueling: the first
    ``hidden_layers - 1`` are shared, the last is split into the value and advantage
    streams (at 1, the paper's two separate streams from the input)."""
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
    loss: str = "mse"
    """'mse': squared TD error (the paper's); 'huber': Huber's loss with δ = 1 on it
    (quadratic within 1, linear beyond), as DQN uses."""
    double_q: bool = False
    """Double Q-learning (van Hasselt et al. 2016): Q-learning's s' action is the online
    network's best (allowed) one, its value read from the target network."""
    n_step: int = 1
    """n-step returns: y = r_t + γ r_{t+1} + ... + γ^{n-1} r_{t+n-1} + γ^n boot(s_{t+n});
    shorter where the episode ends first. 1: the paper's one-step target."""
    demo_margin_weight: float = 0.0
    """λ of DQfD's large-margin loss (Hester et al. 2018) on demonstration transitions,
    λ (max_a [Q(s, a) + l(a_E, a)] − Q(s, a_E)); 0: off (the paper's)."""
    demo_margin: float = 0.8
    """l(a_E, a) for a ≠ a_E in the large-margin loss (DQfD's 0.8)."""
    epsilon_schedule: str = "implementation"
    """'implementation': ε = 0.01 + 0.99 exp(−0.005 e); 'table': 0.005 + 0.995 exp(−0.01 e)
    (e: episodes); 'linear-steps': 1 − 0.95 t / epsilon_decay_steps down to 0.05 (t: the
    run's env steps)."""
    epsilon_decay_steps: int = 50_000
    """The 'linear-steps' schedule's length in env steps (its only use)."""
    epsilon_lag: int = 0
    """Episode e runs with ε(max(e − lag, 0)); the authors' loop decayed ε after each
    episode, so their episode e ≥ 1 ran with ε(e − 1): lag 1."""
    replay_capacity: int = 20000
    """Replay memory size (Table I)."""
    replay_mode: str = "implementation"
    """'implementation': with demonstrations the buffer is unbounded (never evicts);
    without, a FIFO of replay_capacity. 'bounded': always a FIFO of replay_capacity.
    'demos-kept': the demonstrations stay for good and the run's own transitions are a
    FIFO of replay_capacity beside them (DQfD's replay)."""
    mixer: str = "none"
    """k bulldozers: 'none', independent learners sharing one net (a transition per
    bulldozer); 'vdn', value decomposition, Q_tot = sum of the living bulldozers' Qs
    trained on joint transitions and the team reward (:func:`mixer_problem`)."""
    envs_per_run: int = 1
    """Envs each run (seed) plays at once; they share its network and replay. 1: the
    paper's one env."""
    replay_ratio: float = 1.0
    """Minibatch updates per env step of a run (at envs_per_run E: E · ratio updates per
    step of the E envs, a fraction carried over). 1: the paper's one per step."""
    learning_starts: int = 0
    """Env steps of a run before its first update (on top of the buffer holding more than
    a batch)."""
    action_mask: bool = False
    """Use the env's action mask (baselines/learning/masks.py): ε-greedy explores among
    the allowed moves, the greedy action is the best allowed one and Q-learning's target
    maximises over the moves allowed in s' (SARSA's a' is drawn among them). Off: the
    paper's learners, which may walk into fire."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        choices = dict(target_rule=TARGET_RULES, head=HEADS, net=NETS, target_mode=TARGET_MODES,
                       activation=ACTIVATIONS, loss=LOSSES,
                       target_update_unit=TARGET_UNITS, epsilon_schedule=tuple(EPSILON_SCHEDULES),
                       adam_formula=ADAM_FORMULAS, replay_mode=REPLAY_MODES, mixer=MIXERS)
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        for name in ("action_mask", "double_q"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if not isinstance(self.epsilon_lag, int) or isinstance(self.epsilon_lag, bool) \
                or self.epsilon_lag < 0:
            raise ValueError(f"epsilon_lag must be an integer >= 0, got {self.epsilon_lag!r}")
        for name in ("hidden", "batch_size", "target_update", "replay_capacity", "hidden_layers",
                     "n_step", "epsilon_decay_steps", "envs_per_run"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if not 0 <= self.gamma <= 1:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma!r}")
        for name in ("lr", "clip_value", "adam_eps", "replay_ratio"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("demo_margin_weight", "demo_margin"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not isinstance(self.learning_starts, int) or isinstance(self.learning_starts, bool) \
                or self.learning_starts < 0:
            raise ValueError(f"learning_starts must be an integer >= 0, got "
                             f"{self.learning_starts!r}")
        if self.double_q and self.target_rule != "q":
            raise ValueError("double_q=True needs target_rule='q' (SARSA reads the a' it "
                             "takes, there is no max to decouple)")
        if self.net != "mlp" and (self.activation, self.hidden_layers) != ("sigmoid", 1):
            raise ValueError(f"activation and hidden_layers are the MLP's; net={self.net!r} "
                             "takes neither (leave them at 'sigmoid' and 1)")
        if self.mixer == "vdn" and self.target_mode != "full":
            # the VDN loss is the team's TD error on the taken actions alone (learner.py);
            # 'masked' would only rescale it by the 4 outputs: one loss, not two
            raise ValueError(f"mixer='vdn' does not support target_mode={self.target_mode!r}: "
                             "VDN's loss is already on the taken actions only (target_mode="
                             "'full' gives it the full-vector MSE's scale); use target_mode='full'")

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

    @property
    def epsilon_per_step(self) -> bool:
        """Whether ε is scheduled over env steps (else over episodes)."""
        return self.epsilon_schedule == "linear-steps"

    def epsilon(self, episode) -> np.ndarray | float:
        """ε used during (0-based) episode ``episode`` (scalar or array); for the
        'linear-steps' schedule, at (0-based) env step ``episode`` of the run."""
        hi, lo, decay = EPSILON_SCHEDULES[self.epsilon_schedule]
        if self.epsilon_per_step:
            t = np.asarray(episode, dtype=np.float64) / self.epsilon_decay_steps
            out = np.maximum(hi - (hi - lo) * t, lo)
            return float(out) if out.ndim == 0 else out
        e = np.maximum(np.asarray(episode, dtype=np.float64) - self.epsilon_lag, 0.0)
        out = lo + (hi - lo) * np.exp(-decay * e)
        return float(out) if out.ndim == 0 else out


LEARNER_PRESETS: dict[str, dict] = {
    # the authors' implementation: every field's default
    "paper": {},
    # today's DQN practice (CleanRL's dqn.py, SB3's DQN, Rainbow's n-step, double Q);
    # docs/baselines.md, "The modern preset", says why each value
    "modern": dict(
        activation="relu", hidden=256, hidden_layers=2,
        loss="huber", target_mode="masked", double_q=True, n_step=3, gamma=0.99,
        lr=2.5e-4, adam_formula="torch", adam_eps=1e-8, batch_size=64,
        target_update=1000, replay_capacity=100_000, replay_mode="demos-kept",
        epsilon_schedule="linear-steps", epsilon_decay_steps=50_000,
        envs_per_run=8, replay_ratio=0.25, learning_starts=1000, action_mask=True,
    ),
}
"""Named sets of LearnerConfig fields (``ffire train --learner-preset``); the algorithm
(target rule and head) and the flags given beside a preset are set on top of it."""


def learner_preset(name: str, algo: str = "q", **changes) -> LearnerConfig:
    """The learner ``algo`` under preset ``name``, with ``changes`` on top."""
    if name not in LEARNER_PRESETS:
        raise ValueError(f"unknown learner preset {name!r}; choose from {tuple(LEARNER_PRESETS)}")
    fields = dict(LEARNER_PRESETS[name])
    if algo in ALGOS and ALGOS[algo][0] == "sarsa":
        fields.pop("double_q", None)  # SARSA has no max for double Q to decouple
    if changes.get("net", fields.get("net", "mlp")) != "mlp":
        for mlp_only in ("activation", "hidden_layers"):  # a CNN takes neither
            fields.pop(mlp_only, None)
    return LearnerConfig.for_algo(algo, **{**fields, **changes})


def mixer_problem(config: LearnerConfig, n_bulldozers: int, reward_sharing: str) -> str | None:
    """Why ``config.mixer`` cannot train k = ``n_bulldozers`` bulldozers under
    ``reward_sharing`` (None when it can): VDN needs a team to mix (k > 1) and one team
    reward to regress Q_tot on (``reward_sharing="team"``)."""
    if config.mixer == "none":
        return None
    if n_bulldozers < 2:
        return (f"mixer={config.mixer!r} needs n_bulldozers > 1 (a team's Qs to mix); this "
                f"run has n_bulldozers={n_bulldozers}: use mixer='none'")
    if reward_sharing != "team":
        return (f"mixer={config.mixer!r} is trained on the team reward and needs "
                f"reward_sharing='team'; this run has reward_sharing={reward_sharing!r}")
    return None
