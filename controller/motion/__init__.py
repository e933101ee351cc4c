"""Guarded motion of the humanoid and the placer: one checked, watched, recoverable way to move.

:class:`GuardedMotion` plans, checks, streams, settles, brakes and retreats; the modules beside it
hold its parts (streaming, recovery, settings, the lockstep-friendly clock view).
"""

from controller.motion.backing_out import BackingOutWatch
from controller.motion.clock import SteppedClock
from controller.motion.devices import DeviceSet, MotionDevices
from controller.motion.errors import MotionError, MoveRefused
from controller.motion.guarded import GuardedMotion, MovePair
from controller.motion.profiled import synchronised_speeds
from controller.motion.recovery import DeviceRecovery
from controller.motion.sections import Sections, untimed
from controller.motion.settings import MotionCounts, MotionSettings, MotionTally
from controller.motion.streaming import HumanoidSender, moves, setpoint_sink

__all__ = [
    "BackingOutWatch",
    "DeviceRecovery",
    "DeviceSet",
    "GuardedMotion",
    "HumanoidSender",
    "MotionCounts",
    "MotionDevices",
    "MotionError",
    "MotionSettings",
    "MotionTally",
    "MoveRefused",
    "MovePair",
    "Sections",
    "SteppedClock",
    "moves",
    "setpoint_sink",
    "synchronised_speeds",
    "untimed",
]
