"""ManiLong-StackCups-v1: nest the two other cups in the cup of the asked colour (RLBench ``stack_cups``)."""

from __future__ import annotations

from manilong_ms.tasks.cup_stacking import CupStackingEnv, nest_cups
from manilong_ms.tasks.registry import register_solver, register_task


@register_task("ManiLong-StackCups-v1", max_episode_steps=1200)
class StackCupsEnv(CupStackingEnv):
    """
    **Task Description:**
    Three tapered, thin-walled cups stand upright on the table. Pick up the two cups that do not have the
    asked colour by their rims, one at a time, and nest them in the cup that does (6 physical interactions:
    2 x pre-contact, grasp, post-contact).

    **Randomizations:**
    - variation v in 0..19: the base cup (cup 2) gets RLBench colour v, cups 1 and 3 random other colours;
    - the three cups stand upright and unrotated (as in RLBench), uniformly in x in [-0.15, 0.10],
      y in [-0.25, 0.25]: RLBench's 0.40 x 0.60 m boundary less a cup radius spans x in [-0.16, 0.15],
      y in [-0.25, 0.25]; its far side is cut back to keep a cup lifted 30 cm within the xArm7's reach. They
      stand at least 14 cm apart (RLBench: 5 cm and non-overlapping bounding boxes; 14 cm leaves room for the
      open fingers beside a cup). RLBench's random base yaw is dropped: it only turns this layout of uniformly
      placed, round cups.

    **Success Conditions:**
    - cups 1 and 3 both overlap the cylinder inside cup 2 (RLBench's proximity sensor: radius 2 cm, 10 cm tall,
      from 9 mm above cup 2's base, along its axis), tested with points on each cup's bottom and outer wall
      at most 1 cm apart, and
    - no cup is grasped.
    """

    in_slice = True


@register_solver("ManiLong-StackCups-v1")
def solve_stack_cups(env: StackCupsEnv, ex) -> None:
    """RLBench's five waypoints per cup (``cup_stacking.nest_cups``)."""
    nest_cups(env, ex)
