"""ManiLong-TakeItemOutOfDrawer-v1: open the drawer that holds the cube, take the cube out and put it on top of
the chest (RLBench ``take_item_out_of_drawer``)."""

from __future__ import annotations

import numpy as np
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.assets.drawer_chest import drawer_center
from manilong_ms.tasks.base import NearMiss
from manilong_ms.tasks.drawer_scene import (
    CHEST_TOP,
    CUBE_HALF,
    TOP_ITEM_XY,
    TRANSIT_Z,
    DrawerItemEnv,
    across_drawers_yaw,
    chest_point,
    chest_to_world,
    drawer_floor,
    open_chosen_drawer,
    pick_item,
    place_item,
    points_in_box,
    turn_hand_down,
)
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import top_down_grasps

ITEM_IN_DRAWER_Y = 0.117
"""The cube's y in its drawer's frame, centred across the drawer (RLBench: 0.128 m out from the chest's centre
with the drawer closed, i.e. near the drawer front)."""
HAND_DOWN_RISE = 0.10  # after releasing the handle, point the hand down this much higher
TAKE_PULLS = (0.237, 0.20, 0.17)
"""Pull distances the solver tries, longest first (RLBench take_item_out_of_drawer's waypoint2 pulls 0.237 m)."""
TOP_REGION_HALF = (0.15, 0.15, 0.0375)  # RLBench's ``success`` box: 0.30 x 0.30 x 0.075 m ...
TOP_REGION_CENTER = (0.0, 0.023, CHEST_TOP + TOP_REGION_HALF[2])  # ... on the chest top, chest frame
SUCCESS_HALF = (TOP_REGION_HALF[0] + CUBE_HALF, TOP_REGION_HALF[1] + CUBE_HALF, TOP_REGION_HALF[2] + CUBE_HALF / 2)
SUCCESS_CENTER = (TOP_REGION_CENTER[0], TOP_REGION_CENTER[1], TOP_REGION_CENTER[2] + CUBE_HALF / 2)
"""Where the cube's centre must be: RLBench's box widened by the cube's half size (RLBench detects any part of
the cube in the box) sideways and upwards, not downwards, where a centre lower than the top is in the chest."""


@register_task("ManiLong-TakeItemOutOfDrawer-v1", max_episode_steps=1200)
class TakeItemOutOfDrawerEnv(DrawerItemEnv):
    """
    **Task Description:**
    A chest of three drawers stands on the table; a 4 cm cube lies in one of its closed drawers. Open that
    drawer, take the cube out and put it on top of the chest (6 physical interactions: pre-grasp, grasp and pull
    of the handle; pre-grasp, grasp and place of the cube).

    **Randomizations:**
    - variation v in {bottom, middle, top} chooses the drawer that holds the cube (RLBench moves its cube to the
      chosen drawer's height, keeping its place in the chest's plan);
    - the chest's pose as in PutItemInDrawer (layout in ``DrawerItemEnv``): centre 0.60 +- 0.02 m from the
      robot base's axis at a bearing of -0.70 +- 0.10 rad (to the robot's right), drawer fronts facing the base
      turned by -0.70 rad +- pi/8 (RLBench's base rotation bounds), which leaves them facing about +y as
      RLBench's do;
    - the cube lies on the drawer's floor, centred across it, 0.117 m in front of the drawer's centre (RLBench's
      spot, which a 0.237 m pull brings 0.18 m in front of the chest), edges aligned with the chest; all
      drawers closed.

    **Success Conditions:**
    - the cube is in RLBench's 0.30 x 0.30 x 0.075 m ``success`` box on the chest top (centred 0.023 m in front
      of the top's centre): its centre lies in that box widened by the cube's half size sideways and upwards
      (RLBench detects any part of the cube; a centre below the top would be inside the chest). RLBench has no
      "nothing grasped" condition here; neither has this.
    """

    def _initial_item_pose(self, env_idx: torch.Tensor, chest: Pose) -> Pose:
        k = self.variation[env_idx]
        centers = torch.tensor(np.stack([drawer_center(i) for i in range(3)]), dtype=torch.float32, device=k.device)
        floors = torch.tensor([drawer_floor(i) for i in range(3)], dtype=torch.float32, device=k.device)
        local = torch.stack([centers[k, 0], centers[k, 1] + ITEM_IN_DRAWER_Y, floors[k] + CUBE_HALF + 1e-4], -1)
        return Pose.create_from_pq(chest_to_world(chest, local), chest.q)

    def item_on_top(self) -> torch.Tensor:
        """Whether the cube's centre lies in the (widened) success box on the chest top, (num_envs,)."""
        return points_in_box(self.item.pose.p, self.chest.pose, SUCCESS_HALF, SUCCESS_CENTER)

    def evaluate(self):
        return dict(success=self.item_on_top(), item_in_drawer=self.item_in_drawers())

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The drawer holding the cube opened (stages 0..3, OpenDrawer's, to 0.10 m; done too once the cube is
        out of it), then the cube onto the chest top (3..6), its target where the solver puts it."""
        on_top = self.item_on_top()
        out = ~self.item_in_drawers().gather(1, self.variation[:, None])[:, 0]
        local = torch.tensor([*TOP_ITEM_XY, CHEST_TOP + CUBE_HALF], device=on_top.device).expand(len(on_top), -1)
        return self._drawer_then_item_progress(chest_to_world(self.chest.pose, local), on_top, on_top, opened=out)

    def near_misses(self) -> list[NearMiss]:
        """With the cube's drawer out 0.2 m: the cube on the chest top where the solver puts it or in the middle
        (True); on the top 2.5 cm behind the success box, 2.5 cm above it, or still in the opened drawer
        (False). Each edit reads env 0's chosen drawer when it is made."""
        top = CHEST_TOP + CUBE_HALF
        cx, cy, cz = SUCCESS_CENTER

        def put(local):
            """Env 0's chosen drawer out 0.2 m, its cube at ``local`` in the chest frame (or ``local(drawer)``)."""

            def edit(env: TakeItemOutOfDrawerEnv) -> None:
                k = int(env.variation[0])
                env._put_item({k: 0.2}, local(k) if callable(local) else local)

            return edit

        def in_drawer(k: int):  # where the cube lay at reset, carried out with the drawer
            return (0.0, drawer_center(k, 0.2)[1] + ITEM_IN_DRAWER_Y, drawer_floor(k) + CUBE_HALF)

        return [
            NearMiss("cube_on_the_top_where_the_solver_puts_it", put((*TOP_ITEM_XY, top)), True),
            NearMiss("cube_in_the_middle_of_the_top", put((cx, cy, top)), True),
            NearMiss("cube_on_the_top_2.5cm_behind_the_box", put((cx, cy - SUCCESS_HALF[1] - 0.025, top)), False),
            NearMiss("cube_2.5cm_above_the_box", put((cx, cy, cz + SUCCESS_HALF[2] + 0.025)), False),
            NearMiss("cube_still_in_the_opened_drawer", put(in_drawer), False),
        ]


@register_solver("ManiLong-TakeItemOutOfDrawer-v1")
def solve_take_item_out_of_drawer(env: TakeItemOutOfDrawerEnv, ex) -> None:
    """RLBench's waypoints: open the drawer with OpenDrawer's moves (pull 0.237 m, or 0.20 / 0.17 m where that
    or the cube's lift would be out of reach), release and back off; point the hand down; above the cube in the
    drawer, down, close, straight up to above the chest top's height; over the chest top, down, release, up.
    The fingers close across the drawers, so the hand's thin side passes the handles of the drawers above."""
    state = env.task_state()
    yaw = across_drawers_yaw(state)

    def lift_pose(pull: float):  # where the cube is lifted to once the drawer is pulled out by ``pull``
        return top_down_grasps([*(state["item"].p + pull * state["pull_direction"])[:2], TRANSIT_Z], yaw)

    open_chosen_drawer(env, ex, TAKE_PULLS, then=lift_pose)
    item = env.task_state()["item"].p
    turn_hand_down(env, ex, yaw, float(env.agent.tcp.pose.p[0, 2]) + HAND_DOWN_RISE)
    pick_item(ex, item, yaw, min(TRANSIT_Z, item[2] + 0.12), TRANSIT_Z, "item")
    target = chest_point(state, (*TOP_ITEM_XY, 0.0))
    place_item(ex, env, target[:2], CHEST_TOP, yaw, "chest_top")
