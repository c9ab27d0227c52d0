"""ffire_marl: a forest-fire-control simulator for (multi-agent) reinforcement learning."""

from ffire_marl.config import PAPER, FireConfig
from ffire_marl.core import FireCore

__version__ = "0.1.0"
__all__ = ["FireConfig", "FireCore", "PAPER", "__version__"]
