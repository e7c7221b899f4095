"""mavtrack: learn to find and follow a moving ground target with a drone.

Importing the package registers the gymnasium env ``mavtrack/Tracking-v0`` when gymnasium
is already imported (``import gymnasium; import mavtrack``); importing ``mavtrack.env``
registers it too. The package itself needs neither gymnasium nor torch: ``mavtrack fly``
and ``mavtrack sim`` run on the core dependencies alone (``mavtrack.extras``).
"""

from __future__ import annotations

import sys

from sim.tracking import EPISODE_STEPS

__version__ = "0.1.0"

ENV_ID = "mavtrack/Tracking-v0"


def register_env() -> None:
    """Register ``mavtrack/Tracking-v0`` with gymnasium (once; needs the 'train' extra)."""
    import gymnasium as gym

    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="mavtrack.env:TrackingEnv",
            vector_entry_point="mavtrack.vector_env:TrackingVectorEnv",
            max_episode_steps=EPISODE_STEPS,
        )


if sys.modules.get("gymnasium") is not None:
    register_env()

__all__ = ["ENV_ID", "__version__", "register_env"]
