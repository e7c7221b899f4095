"""mavtrack: learn to find and follow a moving ground target with a drone.

Importing the package registers the gymnasium env ``mavtrack/Tracking-v0``.
"""

from __future__ import annotations

import gymnasium as gym

from sim.tracking import EPISODE_STEPS

__version__ = "0.1.0"

ENV_ID = "mavtrack/Tracking-v0"

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="mavtrack.env:TrackingEnv",
        vector_entry_point="mavtrack.vector_env:TrackingVectorEnv",
        max_episode_steps=EPISODE_STEPS,
    )

__all__ = ["ENV_ID", "__version__"]
