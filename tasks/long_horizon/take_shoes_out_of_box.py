"""ManiLong-TakeShoesOutOfBox-v1: open the shoebox's lid and take both shoes out of it onto the table (RLBench's
``take_shoes_out_of_box``)."""

from __future__ import annotations

import math

import torch

from manilong_ms.assets.shoebox import BOX_HEIGHT, FLOOR_TOP, LID_LIMITS, PLATE
from manilong_ms.tasks.base import NearMiss
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.shoebox_scene import (
    IN_BOX,
    ON_TABLE,
    OUT_Y,
    ShoeboxEnv,
    move_shoe,
    push_lid_open,
)

BOX_SLOT_RANGE = (0.004, 0.004)  # half widths of the uniform shift of a shoe from its slot in the box
BOX_SLOT_YAW = math.radians(3)


@register_task("ManiLong-TakeShoesOutOfBox-v1", max_episode_steps=2000)
class TakeShoesOutOfBoxEnv(ShoeboxEnv):
    """
    **Task Description:**
    RLBench's ``take_shoes_out_of_box`` (its model is missing: the box and the shoes are those of
    PutShoesInBox, ``assets/shoebox.py``): a left and a right shoe lie in a shoebox whose lid is closed. Open the
    lid and take both shoes out onto the table beside the box (9 physical interactions: the lid, then each shoe,
    each pre-contact, contact, post-contact). The hand, 20 cm along its closing axis, reaches down between the
    box's side walls to grasp a shoe across its middle (about 1 cm clear of the wall).

    **Randomizations:**
    - the box: its centre uniformly in x in [0.0, 0.06], y in [-0.02, 0.02], its yaw in [-pi/8, -4 deg] (RLBench's
      is [-pi/8, pi/8]; turned only clockwise, the lid's left tab can always be pushed; the position range keeps the
      lid's arc and the table beside the box within the xArm7's reach);
    - the shoes, lying side by side, head to toe, in the box (their length along its depth, 5.2 cm either side of
      its centre line), each shifted uniformly by up to 4 mm and turned by up to 3 deg (the box's inner depth
      leaves them 1.25 cm at either end; RLBench does not resample them).

    **Success Conditions:**
    - both shoes' centres of mass are in the out-of-box volume on the table: either side of the box, 0.2-0.45 m
      from its centre line, from 0.2 m in front of its centre to 0.15 m behind it, up to 0.1 m over the table
      (RLBench's ``success_out_box`` is not known; the lid may be open or closed), and
    - nothing is grasped (neither shoe nor the lid).
    """

    hidden_at_reset = ("shoe1", "shoe2")  # in the closed box

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        box = self._place_box(len(env_idx))
        self._place_shoes(box, IN_BOX, BOX_SLOT_RANGE, BOX_SLOT_YAW, FLOOR_TOP)

    def evaluate(self):
        out = self.shoes_out_of_box()
        both = out.all(-1)
        return dict(
            success=self.unless_grasped(both, lambda: self.grasped().any(-1)),
            num_out=out.sum(-1),
            lid_angle=self.lid_angle(),
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``ShoeboxEnv.progress``: the lid, then the shoes onto their slots on the table."""
        return self.progress(self.shoes_out_of_box(), ON_TABLE, 0.0)

    def near_misses(self) -> list[NearMiss]:
        """With the lid open: both shoes on the table in their slots beside the box, or the other way round (True);
        both out with the lid closed again (True); shoe 2 still in the box; shoe 2 on the table just in front of
        the box, outside the out-of-box volume; shoe 2 on the table 2 cm short of the volume's inner edge; shoe 2
        lying across the box's side wall, its centre over the wall; shoe 2 in its table slot but still held; the
        lid closed and shoe 2 lying on it (False)."""
        (x1, y1, yaw1), (x2, y2, yaw2) = ON_TABLE
        in_box = IN_BOX[1]

        def put(placed: dict[int, tuple[float, float, float, float]], lid: float = LID_LIMITS[1]):
            def edit(env: TakeShoesOutOfBoxEnv) -> None:
                env._set_lid(lid)
                for k, (x, y, z, yaw) in placed.items():
                    env._put_shoe(k, x, y, z, yaw)

            return edit

        def held(env: TakeShoesOutOfBoxEnv) -> None:
            env._put_shoe(0, x1, y1, 0.0, yaw1)
            env._hold_shoe(1, x2, y2, 0.0, yaw2)

        both = {0: (x1, y1, 0.0, yaw1), 1: (x2, y2, 0.0, yaw2)}
        swapped = {0: (x2, y2, 0.0, yaw2), 1: (x1, y1, 0.0, yaw1)}
        short = OUT_Y[0] - 0.02  # the centre 2 cm nearer the box than the volume (the shoe along the box's depth)
        return [
            NearMiss("both_shoes_in_their_table_slots", put(both), True),
            NearMiss("both_shoes_out_the_other_way_round", put(swapped), True),
            NearMiss("both_shoes_out_lid_closed_again", put(both, LID_LIMITS[0]), True),
            NearMiss(
                "shoe_2_still_in_the_box", put({0: both[0], 1: (in_box[0], in_box[1], FLOOR_TOP, in_box[2])}), False
            ),
            NearMiss("shoe_2_in_front_of_the_box", put({0: both[0], 1: (-0.18, 0.0, 0.0, math.pi / 2)}), False),
            NearMiss("shoe_2_2cm_short_of_the_volume", put({0: both[0], 1: (x2, -short, 0.0, 0.0)}), False),
            NearMiss(
                "shoe_2_across_the_side_wall", put({0: both[0], 1: (0.0, -0.175 + PLATE / 2, BOX_HEIGHT, yaw2)}), False
            ),
            NearMiss("shoe_2_in_its_table_slot_still_held", held, False),
            NearMiss("shoe_2_on_the_closed_lid", put({0: both[0], 1: (0.0, 0.0, BOX_HEIGHT + 0.01, 0.0)}, 0.0), False),
        ]


@register_solver("ManiLong-TakeShoesOutOfBox-v1")
def solve_take_shoes_out_of_box(env: TakeShoesOutOfBoxEnv, ex) -> None:
    """Push the lid open by a tab (``push_lid_open``), then each shoe, the left one first, picked up across its
    middle in the box and put down on the table in its slot beside the box (``move_shoe``)."""
    push_lid_open(env, ex)
    for k, slot in enumerate(ON_TABLE):
        move_shoe(env, ex, k, slot, 0.0)
