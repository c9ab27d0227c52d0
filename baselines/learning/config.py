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
NETS = ("mlp", "cnn")
TARGET_MODES = ("full", "masked")
TARGET_UNITS = ("steps", "episodes")
EPSILON_SCHEDULES = {
    # name: (eps_max, eps_min, decay)
    "implementation": (1.0, 0.01, 0.005),
    "table": (1.0, 0.005, 0.01),
}
ADAM_FORMULAS = ("keras", "torch")
REPLAY_MODES = ("implementation", "bounded")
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
    """Sigmoid units per hidden layer (per stream for the dueling head); the MLP's only."""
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
    epsilon_lag: int = 0
    """Episode e runs with ε(max(e − lag, 0)); the authors' loop decayed ε after each
    episode, so their episode e ≥ 1 ran with ε(e − 1): lag 1."""
    replay_capacity: int = 20000
    """Replay memory size (Table I)."""
    replay_mode: str = "implementation"
    """'implementation': with demonstrations the buffer is unbounded (never evicts);
    without, a FIFO of replay_capacity. 'bounded': always a FIFO of replay_capacity."""
    mixer: str = "none"
    """k bulldozers: 'none', independent learners sharing one net (a transition per
    bulldozer); 'vdn', value decomposition, Q_tot = sum of the living bulldozers' Qs
    trained on joint transitions and the team reward (:func:`mixer_problem`)."""
    action_mask: bool = False
    """Use the env's action mask (baselines/learning/masks.py): ε-greedy explores among
    the allowed moves, the greedy action is the best allowed one and Q-learning's target
    maximises over the moves allowed in s' (SARSA's a' is drawn among them). Off: the
    paper's learners, which may walk into fire."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        choices = dict(target_rule=TARGET_RULES, head=HEADS, net=NETS, target_mode=TARGET_MODES,
                       target_update_unit=TARGET_UNITS, epsilon_schedule=tuple(EPSILON_SCHEDULES),
                       adam_formula=ADAM_FORMULAS, replay_mode=REPLAY_MODES, mixer=MIXERS)
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if not isinstance(self.action_mask, bool):
            raise ValueError(f"action_mask must be True or False, got {self.action_mask!r}")
        if not isinstance(self.epsilon_lag, int) or isinstance(self.epsilon_lag, bool) \
                or self.epsilon_lag < 0:
            raise ValueError(f"epsilon_lag must be an integer >= 0, got {self.epsilon_lag!r}")
        for name in ("hidden", "batch_size", "target_update", "replay_capacity"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if not 0 <= self.gamma <= 1:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma!r}")
        for name in ("lr", "clip_value", "adam_eps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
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

    def epsilon(self, episode) -> np.ndarray | float:
        """ε used during (0-based) episode ``episode`` (scalar or array)."""
        hi, lo, decay = EPSILON_SCHEDULES[self.epsilon_schedule]
        e = np.maximum(np.asarray(episode, dtype=np.float64) - self.epsilon_lag, 0.0)
        out = lo + (hi - lo) * np.exp(-decay * e)
        return float(out) if out.ndim == 0 else out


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
