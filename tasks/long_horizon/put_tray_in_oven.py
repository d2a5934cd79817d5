"""ManiLong-PutTrayInOven-v1: open the oven's door, take the baking tray off the oven top and slide it onto the
rack (RLBench ``put_tray_in_oven``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch

from manilong_ms.assets.oven import FRONT_X, OVEN_TOP, RACK_TOP, TRAY_SIZE
from manilong_ms.tasks.base import NearMiss, np_pose
from manilong_ms.tasks.oven_scene import (
    EDGE_GRIP,
    GRIP_Z,
    PRE_GRASP,
    TRAY_HALF_DEPTH,
    TRAY_IN_X,
    TRAY_ON_RACK_Z,
    OvenEnv,
    grasp_tray,
    open_the_door,
)
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.skills import aim_held, insert_along, lift, pull_along, release_and_retreat

OVERHANG = (0.03, 0.045)  # how far the tray's near edge sticks out over the oven top's front edge
TRAY_Y_RANGE = 0.05  # half width of the uniform tray position across the oven top (oven frame y)
LIFT = 0.012  # the tray is lifted this far off the oven top, and carried this far above the rack into the oven
CLEAR = 0.03  # the tray's far edge this far in front of the oven's front before it is lowered
PLACE_X = TRAY_IN_X + 0.006
"""Oven-frame x of the tray's centre where the solver puts it on the rack: its near edge 3 cm behind the front
face (TakeTrayOutOfOven's start, 6 mm further in)."""
PLACE_DROP = 0.003  # the tray is released this far above the rack


@register_task("ManiLong-PutTrayInOven-v1", max_episode_steps=1500)
class PutTrayInOvenEnv(OvenEnv):
    """
    **Task Description:**
    An oven stands on the table with its door closed; a baking tray lies on top of it. Open the door, take the
    tray off the top and put it on the rack inside the oven (6 physical interactions: grasp the handle, swing the
    door down, press it flat; grasp the tray's edge, carry it down in front of the oven, slide it onto the rack).

    The oven, the door's opening and the tray's grasp are TakeTrayOutOfOven's (``assets/oven.py``,
    ``tasks/oven_scene.py``): the door is swung 30 degrees down along its arc by its handle, then pressed flat
    from above; the tray is held physically by its near edge, one finger on the rim and one under the floor
    where it overhangs the oven top, and slid onto the rack level, then lowered onto it and released (RLBench's
    Panda drops it from 3.8 cm with ``open_gripper(0.5)``).

    **Randomizations:**
    - the oven's pose (``OvenEnv``): centre x 0.33 +- 0.02, y +- 0.05, the door facing the robot turned by up to
      +- pi/8 (RLBench: +- pi/4);
    - the tray lies flat on the oven top, edges aligned with the oven (RLBench resamples it with no rotation),
      its near edge 3.0-4.5 cm out over the top's front edge (RLBench's ``oven_tray_boundary`` lets it stick out
      3-6 cm; the lower finger goes under that overhang), shifted by up to +- 5 cm across the oven (RLBench
      +- 12.5 cm: the xArm7 reaches the top's front only near the middle with a level hand);
    - the door starts closed and the rack fully in, at rest.

    **Success Conditions:**
    - a surface point of the tray (a grid at most 1 cm apart on every face of its floor and rims) lies in
      RLBench's rack volume, a 0.30 x 0.50 x 0.02 m box on the rack plate that moves with the rack (RLBench's
      ``DetectedCondition``, which tests any overlap), and
    - every such point lies behind the oven's front face: the tray is in the oven, so that the door could close
      (stricter than RLBench, where a tray resting half out of the oven across the rack's front edge overlaps the
      volume too), and
    - the tray is not grasped (RLBench's ``NothingGrasped``). The door's angle is not part of it, as in RLBench.
    """

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        oven = self._place_oven(b)
        overhang = OVERHANG[0] + (OVERHANG[1] - OVERHANG[0]) * torch.rand(b)
        y = (2 * torch.rand(b) - 1) * TRAY_Y_RANGE
        top = torch.full((b,), OVEN_TOP + TRAY_SIZE[2] / 2)
        self._set_tray(oven, torch.stack([FRONT_X - overhang + TRAY_HALF_DEPTH, y, top], -1))

    def tray_in_oven(self) -> torch.Tensor:
        return self.tray_in_rack() & self.tray_behind_front()

    def evaluate(self):
        inside = self.tray_in_oven()
        return dict(
            success=self.unless_grasped(inside, self.tray_grasped),
            tray_in_oven=inside,
            door_angle=self.door_angle(),
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The door opened (stages 0..3), then the tray grasped (4), held in the oven on the rack (5), released
        there (6); the distance is the tray's centre to where the solver puts it on the rack once held."""
        inside = self.tray_in_oven()
        success = inside & ~self.tray_grasped()
        target = self.oven_point((PLACE_X, 0.0, TRAY_ON_RACK_Z))
        return self._door_then_tray_progress(target, inside, success)

    def near_misses(self) -> list[NearMiss]:
        """On the rack where the solver puts it, with the door open or closed again (True); on the rack but half
        out of the oven (its centre over the rack's front edge: half of it in the rack volume, half in front of the
        oven), 2.5 cm above the rack volume, on the opened door, still on the oven top with the door opened only
        30 degrees, or held by the gripper on the rack (False)."""
        on_rack = (PLACE_X, 0.0, TRAY_ON_RACK_Z)
        top = (FRONT_X - 0.035 + TRAY_HALF_DEPTH, 0.0, OVEN_TOP + TRAY_SIZE[2] / 2)

        def put(local, door: float = math.pi / 2):
            def edit(env: PutTrayInOvenEnv) -> None:
                env._set_joints(door)
                env._put_tray(local)

            return edit

        rack_front = FRONT_X + 0.07  # the rack plate's front edge (oven frame)
        above = RACK_TOP + 0.015 + 0.025 + TRAY_SIZE[2] / 2  # the floor 2.5 cm above the 2 cm volume's top
        return [
            NearMiss("tray_on_the_rack_where_the_solver_puts_it", put(on_rack), True),
            NearMiss("tray_on_the_rack_door_closed_again", put(on_rack, 0.0), True),
            NearMiss("tray_half_out_of_the_oven_across_the_rack_front", put((rack_front, 0.0, TRAY_ON_RACK_Z)), False),
            NearMiss("tray_2.5cm_above_the_rack_volume", put((PLACE_X, 0.0, above)), False),
            NearMiss("tray_on_the_opened_door", put((FRONT_X - 0.2, 0.0, 0.1 + 0.006 + TRAY_SIZE[2] / 2)), False),
            NearMiss("door_opened_only_30deg_tray_on_the_oven_top", put(top, 0.52), False),
            NearMiss("tray_still_held_on_the_rack", lambda e: e._hold_tray(on_rack), False),
        ]


@register_solver("ManiLong-PutTrayInOven-v1")
def solve_put_tray_in_oven(env: PutTrayInOvenEnv, ex) -> None:
    """RLBench's waypoints: open the door (wp0-4: grasp the handle, swing it down along its arc, release, press it
    flat); in front of the tray's near edge on the oven top, onto it and close (wp5-6), lift (wp7), pull it off
    the top and lower it in front of the oven to rack height (wp8-9), slide it in over the rack (wp10), lower it
    onto the rack, open and back off. The moves into the oven put the tray, not the TCP, where it belongs
    (``aim_held``)."""
    open_the_door(env, ex)
    state = env.task_state()
    oven, into = state["oven"], state["into"]

    def carry(grasp: sapien.Pose) -> list[sapien.Pose]:  # the moves below, as planned from the grasp
        up = sapien.Pose(grasp.p + [0.0, 0.0, LIFT], grasp.q)
        off_by = (oven.inv() * grasp).p[0] - EDGE_GRIP + TRAY_SIZE[0] - (FRONT_X - CLEAR)
        off = sapien.Pose(up.p - off_by * into, grasp.q)
        y = (oven.inv() * grasp).p[1]
        front = oven * sapien.Pose(p=[FRONT_X - CLEAR - TRAY_SIZE[0] + EDGE_GRIP, y, TRAY_ON_RACK_Z + GRIP_Z + LIFT])
        inside = oven * sapien.Pose(p=[PLACE_X - TRAY_HALF_DEPTH + EDGE_GRIP, y, TRAY_ON_RACK_Z + GRIP_Z + LIFT])
        return [up, off, sapien.Pose(front.p, grasp.q), sapien.Pose(inside.p, grasp.q)]

    grasp_tray(env, ex, carry)
    here = np_pose(env.agent.tcp)
    lift(ex, sapien.Pose(here.p + [0.0, 0.0, LIFT], here.q), "tray")
    tcp_x = (oven.inv() * np_pose(env.agent.tcp)).p[0]
    pull_along(ex, -into, tcp_x - EDGE_GRIP + TRAY_SIZE[0] - (FRONT_X - CLEAR), "tray_off_the_top")
    y = (oven.inv() * np_pose(env.tray)).p[1]
    target = (oven * sapien.Pose(p=[PLACE_X, y, TRAY_ON_RACK_Z])).p
    front = aim_held(ex, env.tray, target + [0.0, 0.0, LIFT]) - (PLACE_X - (FRONT_X - CLEAR - TRAY_HALF_DEPTH)) * into
    ex.move(sapien.Pose(front, np_pose(env.agent.tcp).q), linear=True, collision=False, label="lower_tray")
    inside = aim_held(ex, env.tray, target + [0.0, 0.0, LIFT])
    insert_along(ex, into, float(np.dot(inside - np_pose(env.agent.tcp).p, into)), "tray")
    down = aim_held(ex, env.tray, target + [0.0, 0.0, PLACE_DROP])
    ex.move(sapien.Pose(down, np_pose(env.agent.tcp).q), linear=True, collision=False, label="onto_rack")
    release_and_retreat(ex, -PRE_GRASP * into, "tray")
