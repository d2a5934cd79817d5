"""ManiLong-PutShoesInBox-v1: open the shoebox's lid and put both shoes in it (RLBench's ``put_shoes_in_box``)."""

from __future__ import annotations

import math

import torch

from manilong_ms.assets.shoebox import BOX_HEIGHT, FLOOR_TOP, LID_LIMITS, PLATE
from manilong_ms.tasks.base import NearMiss
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.shoebox_scene import IN_BOX, ON_TABLE, ShoeboxEnv, move_shoe, push_lid_open

TABLE_XY_RANGE = (0.02, 0.015)  # half widths of the uniform shift of a shoe from its table slot (box frame)
TABLE_YAW_RANGE = math.radians(15)


@register_task("ManiLong-PutShoesInBox-v1", max_episode_steps=2000)
class PutShoesInBoxEnv(ShoeboxEnv):
    """
    **Task Description:**
    RLBench's ``put_shoes_in_box`` (its model is missing: the box and the shoes are invented, to the estimates
    of ``docs/RLBENCH_TASKS.md`` 4.15): a shoebox with its lid closed stands on the table with a left and a right
    shoe beside it. Open the lid and put both shoes in the box (9 physical interactions: the lid, then each shoe,
    each pre-contact, contact, post-contact). The box (0.25 x 0.35 x 0.15 m) is a fixed-root articulation with
    a 0.15 kg lid on a revolute hinge along its back edge ([0, 2.37] rad; RLBench's limits are [-0.25, 2.37]: see
    ``assets/shoebox.py``) with two tabs to push it up by; past vertical the lid falls back onto its open limit and
    stays there. The shoes are procedural concave meshes (a sole, an upper rounding over into a toe box, a foot
    opening), coacd-decomposed, 0.2 kg, scaled from RLBench's estimated 0.25 x 0.09 x 0.09 m to 0.213 x 0.068 x
    0.074 m so that the xArm7's 8 cm hand grasps one top-down across its middle (5.5 cm there) and two fit side
    by side in the box with the hand between its walls.

    **Randomizations:**
    - the box: its centre uniformly in x in [0.0, 0.06], y in [-0.02, 0.02], its yaw in [-pi/8, -4 deg] (RLBench's
      is [-pi/8, pi/8]; turned only clockwise, the lid's left tab can always be pushed; the position range keeps the
      lid's arc and the far shoe within the xArm7's reach);
    - the shoes, lying on the table either side of the box (box frame: 6 cm to the front of its centre, 0.31 m
      to each side, length along its width, toes pointing away from it), each shifted uniformly by up to 2 cm
      along the box's depth and 1.5 cm along its width and turned by up to 15 deg (RLBench does not resample
      them).

    **Success Conditions:**
    - both shoes' centres of mass are inside the box: within its inner walls, over its floor and under its rim
      (RLBench's ``success_in_box`` volume; the lid may be open or closed), and
    - nothing is grasped (neither shoe nor the lid).
    """

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        box = self._place_box(len(env_idx))
        self._place_shoes(box, ON_TABLE, TABLE_XY_RANGE, TABLE_YAW_RANGE, 0.0)

    def evaluate(self):
        inside = self.shoes_in_box()
        both = inside.all(-1)
        return dict(
            success=self.unless_grasped(both, lambda: self.grasped().any(-1)),
            num_in_box=inside.sum(-1),
            lid_angle=self.lid_angle(),
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``ShoeboxEnv.progress``: the lid, then the shoes into their slots in the box."""
        return self.progress(self.shoes_in_box(), IN_BOX, FLOOR_TOP)

    def near_misses(self) -> list[NearMiss]:
        """With the lid open: both shoes in their slots in the box, or the other way round (True); both in the box
        with the lid closed again on them (True: RLBench's detector does not read the lid); shoe 2 still on the
        table, 2 cm outside the box's front wall, or lying across the box's side wall, its centre over the wall;
        shoe 2 in its slot but still held (False); the lid closed and shoe 2 lying on it (False)."""
        (x1, y1, yaw1), (x2, y2, yaw2) = IN_BOX
        in_front = -(0.125 + 0.02 + 0.035)  # along the front wall, 2 cm out (the shoe is 7 cm wide)

        def put(placed: dict[int, tuple[float, float, float, float]], lid: float = LID_LIMITS[1]):
            def edit(env: PutShoesInBoxEnv) -> None:
                env._set_lid(lid)
                for k, (x, y, z, yaw) in placed.items():
                    env._put_shoe(k, x, y, z, yaw)

            return edit

        def held(env: PutShoesInBoxEnv) -> None:
            env._set_lid(LID_LIMITS[1])
            env._put_shoe(0, x1, y1, FLOOR_TOP, yaw1)
            env._hold_shoe(1, x2, y2, FLOOR_TOP, yaw2)

        both = {0: (x1, y1, FLOOR_TOP, yaw1), 1: (x2, y2, FLOOR_TOP, yaw2)}
        swapped = {0: (x2, y2, FLOOR_TOP, yaw2), 1: (x1, y1, FLOOR_TOP, yaw1)}
        on_rim = {0: both[0], 1: (0.0, -0.175 + PLATE / 2, BOX_HEIGHT, math.pi / 2)}
        return [
            NearMiss("both_shoes_in_their_slots", put(both), True),
            NearMiss("both_shoes_in_the_box_the_other_way_round", put(swapped), True),
            NearMiss("both_shoes_in_the_box_lid_closed_again", put(both, LID_LIMITS[0]), True),
            NearMiss("shoe_2_still_on_the_table", put({0: both[0]}), False),
            NearMiss(
                "shoe_2_2cm_outside_the_front_wall", put({0: both[0], 1: (in_front, 0.0, 0.0, math.pi / 2)}), False
            ),
            NearMiss("shoe_2_across_the_side_wall", put(on_rim), False),
            NearMiss("shoe_2_in_its_slot_still_held", held, False),
            NearMiss("shoe_2_on_the_closed_lid", put({0: both[0], 1: (0.0, 0.0, BOX_HEIGHT + 0.01, 0.0)}, 0.0), False),
        ]


@register_solver("ManiLong-PutShoesInBox-v1")
def solve_put_shoes_in_box(env: PutShoesInBoxEnv, ex) -> None:
    """Push the lid open by a tab (``push_lid_open``), then each shoe, the left one first, picked up across its
    middle and put down in its slot in the box (``move_shoe``)."""
    push_lid_open(env, ex)
    for k, slot in enumerate(IN_BOX):
        move_shoe(env, ex, k, slot, FLOOR_TOP)
