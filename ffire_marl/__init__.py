"""ffire_marl: a forest-fire-control simulator for (multi-agent) reinforcement learning."""

from ffire_marl.config import IMPLEMENTATION, PAPER, PRESETS, FireConfig, preset
from ffire_marl.core import FireCore

# adapters (thin views of FireCore)
from ffire_marl import forest_fire_v0  # noqa: E402  (PettingZoo: parallel_env / raw_env / env)
from ffire_marl.gym_env import ENV_ID, ForestFireEnv  # noqa: E402
from ffire_marl.vector_env import ForestFireVectorEnv  # noqa: E402

__version__ = "0.5.0"
__all__ = [
    "ENV_ID",
    "FireConfig",
    "FireCore",
    "ForestFireEnv",
    "ForestFireVectorEnv",
    "IMPLEMENTATION",
    "PAPER",
    "PRESETS",
    "__version__",
    "forest_fire_v0",
    "preset",
]


def _register() -> None:
    """Register ``ffire_marl/ForestFire-v0`` with Gymnasium once (safe on re-import/reload)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="ffire_marl.gym_env:ForestFireEnv",
            vector_entry_point="ffire_marl.vector_env:ForestFireVectorEnv",
        )


_register()
