"""ManiLong-TakeTrayOutOfOven-v1: open the oven's door, take the baking tray off the rack and put it on top of the
oven (RLBench ``take_tray_out_of_oven``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch

from manilong_ms.assets.oven import FRONT_X, OVEN_TOP, TRAY_SIZE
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
from manilong_ms.tasks.skills import aim_held, lift, pull_along, release_and_retreat

TRAY_Y_RANGE = 0.02  # half width of the uniform tray position across the rack
TRAY_X_RANGE = 0.005
LIFT = 0.04  # RLBench's waypoint6: 4 cm up off the rack
CLEAR = 0.03  # the tray's far edge this far in front of the oven's front before it is raised
TOP_OVERHANG = 0.035  # the tray is put on the oven top with its near edge this far out over the front
TOP_CLEARANCE = 0.025  # the tray's underside clears the oven top by this much in transit
TOP_X = FRONT_X - TOP_OVERHANG + TRAY_HALF_DEPTH
"""Oven-frame x of the tray's centre where the solver puts it on the oven top."""


@register_task("ManiLong-TakeTrayOutOfOven-v1", max_episode_steps=1500)
class TakeTrayOutOfOvenEnv(OvenEnv):
    """
    **Task Description:**
    An oven stands on the table with its door closed; a baking tray lies on its rack. Open the door, take the tray
    out and put it on top of the oven (6 physical interactions: grasp the handle, swing the door down, press it
    flat; grasp the tray's edge, pull it out, put it on the oven top).

    The oven is RLBench's (``assets/oven.py``): a 0.43 x 0.57 x 0.60 m body with an open front, a door hinged along
    its bottom edge 0.10 m up with a handle bar 0.39 m up, and a rack plate on a prismatic joint at 0.288 m. The
    door is a real revolute joint: the gripper holds the handle and swings it 30 degrees down along its arc, then
    (as RLBench's waypoints 3-4 do) presses the door's inside down until it lies flat; the hand cannot hold the
    handle further without ending under the door. The tray (21 x 30 cm, 5 mm floor with 1 cm rims, 0.15 kg) is
    held physically by its near edge, one finger on the rim and one under the floor where it overhangs the rack.

    **Randomizations:**
    - the oven's pose (``OvenEnv``): centre x 0.33 +- 0.02, y +- 0.05, the door facing the robot turned by up to
      +- pi/8 (RLBench: the model's 52.6 degrees, +- pi/4 base rotation; the xArm7 reaches the tray's edge inside
      the oven and the oven top only from the front);
    - the tray lies on the rack, edges aligned with the oven, its near edge 2.4 cm behind the front face
      (RLBench's place) +- 5 mm, and shifted by up to +- 2 cm across the rack (RLBench does not move it);
    - the door starts closed and the rack fully in, at rest.

    **Success Conditions:**
    - no surface point of the tray (a grid at most 1 cm apart on every face of its floor and rims) lies in
      RLBench's rack volume, a 0.30 x 0.50 x 0.02 m box on the rack plate that moves with the rack (RLBench's
      negated ``DetectedCondition``, which tests any overlap), and
    - the tray is not grasped (RLBench's ``NothingGrasped``), and it has not fallen off the table.
    """

    hidden_at_reset = ("oven_rack", "tray")

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        oven = self._place_oven(b)
        x = TRAY_IN_X + (2 * torch.rand(b) - 1) * TRAY_X_RANGE
        y = (2 * torch.rand(b) - 1) * TRAY_Y_RANGE
        self._set_tray(oven, torch.stack([x, y, torch.full((b,), TRAY_ON_RACK_Z)], -1))

    def evaluate(self):
        in_rack = self.tray_in_rack()
        out = ~in_rack & (self.tray.pose.p[:, 2] > self.FALLEN_Z)
        return dict(
            success=self.unless_grasped(out, self.tray_grasped),
            tray_in_rack=in_rack,
            door_angle=self.door_angle(),
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The door opened (stages 0..3), then the tray grasped (4), held out of the rack volume (5), and put down
        out of it (6); the distance is the tray's centre to where the solver puts it on the oven top once held."""
        success = self.evaluate()["success"]
        target = self.oven_point((TOP_X, 0.0, OVEN_TOP + TRAY_SIZE[2] / 2))
        return self._door_then_tray_progress(target, ~self.tray_in_rack(), success)

    def near_misses(self) -> list[NearMiss]:
        """With the door open: the tray on the oven top where the solver puts it or on the opened door (True); on
        the rack where it started, pulled half out of the oven (half of it still over the rack volume), lifted
        1 cm off the rack (still in the 2 cm volume), or held by the gripper over the oven top (False); and the door
        opened only 30 degrees with the tray still on the rack (False)."""
        top = (TOP_X, 0.0, OVEN_TOP + TRAY_SIZE[2] / 2)
        rack_front = FRONT_X + 0.07  # the rack plate's front edge (oven frame)

        def put(local, door: float = math.pi / 2):
            def edit(env: TakeTrayOutOfOvenEnv) -> None:
                env._set_joints(door)
                env._put_tray(local)

            return edit

        return [
            NearMiss("tray_on_the_oven_top_where_the_solver_puts_it", put(top), True),
            NearMiss("tray_on_the_opened_door", put((FRONT_X - 0.2, 0.0, 0.1 + 0.006 + TRAY_SIZE[2] / 2)), True),
            NearMiss("tray_on_the_rack_where_it_started", put((TRAY_IN_X, 0.0, TRAY_ON_RACK_Z)), False),
            NearMiss(
                "tray_half_out_of_the_oven_half_in_the_rack_volume",
                put((rack_front, 0.0, TRAY_ON_RACK_Z)),
                False,
            ),
            NearMiss("tray_lifted_1cm_off_the_rack", put((TRAY_IN_X, 0.0, TRAY_ON_RACK_Z + 0.01)), False),
            NearMiss("door_opened_only_30deg_tray_on_the_rack", put((TRAY_IN_X, 0.0, TRAY_ON_RACK_Z), 0.52), False),
            NearMiss("tray_still_held_over_the_oven_top", lambda e: e._hold_tray((TOP_X, 0.0, OVEN_TOP + 0.03)), False),
        ]


@register_solver("ManiLong-TakeTrayOutOfOven-v1")
def solve_take_tray_out_of_oven(env: TakeTrayOutOfOvenEnv, ex) -> None:
    """RLBench's waypoints: open the door (wp0-4: grasp the handle, swing it down along its arc, release, press it
    flat); in front of the tray's near edge, onto it and close (wp5), lift 4 cm (wp6), pull it out until its far
    edge clears the front (wp7), raise it above the oven top (wp8), over the top and down, open (wp9), back off.
    The moves onto the top put the tray, not the TCP, where it belongs (``aim_held``)."""
    open_the_door(env, ex)
    state = env.task_state()
    oven, into = state["oven"], state["into"]
    oven_top = OVEN_TOP + TOP_CLEARANCE + GRIP_Z + TRAY_SIZE[2] / 2  # TCP height carrying the tray over the top

    def carry(grasp: sapien.Pose) -> list[sapien.Pose]:  # the moves below, as planned from the grasp
        up = sapien.Pose(grasp.p + [0.0, 0.0, LIFT], grasp.q)
        out_by = (oven.inv() * grasp).p[0] - EDGE_GRIP + TRAY_SIZE[0] - (FRONT_X - CLEAR)
        out = sapien.Pose(up.p - out_by * into, grasp.q)
        high = sapien.Pose([*out.p[:2], oven_top], grasp.q)
        over = oven * sapien.Pose(p=[TOP_X - TRAY_HALF_DEPTH + EDGE_GRIP, (oven.inv() * grasp).p[1], oven_top])
        down = over.p - [0.0, 0.0, TOP_CLEARANCE]
        back = down - PRE_GRASP * into
        return [up, out, high, sapien.Pose(over.p, grasp.q), sapien.Pose(down, grasp.q), sapien.Pose(back, grasp.q)]

    grasp_tray(env, ex, carry)
    here = np_pose(env.agent.tcp)
    lift(ex, sapien.Pose(here.p + [0.0, 0.0, LIFT], here.q), "tray")
    tcp_x = (oven.inv() * np_pose(env.agent.tcp)).p[0]
    far_edge = tcp_x - EDGE_GRIP + TRAY_SIZE[0]
    pull_along(ex, -into, far_edge - (FRONT_X - CLEAR), "tray_out")
    here = np_pose(env.agent.tcp)
    rise = OVEN_TOP + TOP_CLEARANCE - (env.tray.pose.p[0, 2].item() - TRAY_SIZE[2] / 2)
    lift(ex, sapien.Pose(here.p + [0.0, 0.0, rise], here.q), "tray_over_the_top")
    target = (oven * sapien.Pose(p=[TOP_X, (oven.inv() * np_pose(env.tray)).p[1], OVEN_TOP + TRAY_SIZE[2] / 2])).p
    over = aim_held(ex, env.tray, target + [0.0, 0.0, TOP_CLEARANCE])
    pull_along(ex, over - np_pose(env.agent.tcp).p, float(np.linalg.norm(over - np_pose(env.agent.tcp).p)), "tray_in")
    down = aim_held(ex, env.tray, target + [0.0, 0.0, 0.004])
    ex.move(sapien.Pose(down, np_pose(env.agent.tcp).q), linear=True, collision=False, label="lower_tray")
    release_and_retreat(ex, -PRE_GRASP * into, "tray")
