"""The world: Eq. 1 kinematics, target motion models, tasks, and the tracking geometry.

The world modules (``sim.dynamics``, ``sim.targets``, ``sim.tasks``, ``sim.tracking``,
``sim.world``) import none of gymnasium, MAVLink or Rerun; the env, the MAVLink vehicle
and the flight controller all build on them. The MAVLink vehicle itself lives in
:mod:`sim.mavlink`, with the protocol facts it shares with the controller in
:mod:`sim.mavlink.protocol`.
"""

from sim.dynamics import TARGET_LIMITS, UAV_LIMITS, Limits, kinematics_step, wrap_angle
from sim.tasks import BUILTIN_TASKS, Task, get_task, load_task_file, resolve_task
from sim.tracking import RewardParams, observation, reward

__all__ = [
    "BUILTIN_TASKS",
    "TARGET_LIMITS",
    "UAV_LIMITS",
    "Limits",
    "RewardParams",
    "Task",
    "get_task",
    "kinematics_step",
    "load_task_file",
    "observation",
    "resolve_task",
    "reward",
    "wrap_angle",
]
