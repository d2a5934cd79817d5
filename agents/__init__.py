"""The xArm7 + parallel-gripper agent and its motion planner."""

from manilong_ms.agents.xarm7 import XArm7

__all__ = ["XArm7"]
