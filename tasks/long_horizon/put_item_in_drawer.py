"""ManiLong-PutItemInDrawer-v1: open the chosen drawer, then put the cube from the chest top into it (RLBench
``put_item_in_drawer``). The chest, its layout and the drawer and cube moves are the drawer scene's
(``tasks/drawer_scene.py``)."""

from __future__ import annotations

import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.assets.drawer_chest import DRAWER_HEIGHT, DRAWER_WALL, drawer_center, drawer_interior
from manilong_ms.tasks.base import NearMiss
from manilong_ms.tasks.drawer_scene import (
    CHEST_TOP,
    CUBE_HALF,
    PLACE_IN_DRAWER_Y,
    TOP_ITEM_XY,
    TRANSIT_Z,
    DrawerItemEnv,
    across_drawers_yaw,
    chest_point,
    chest_to_world,
    drawer_floor,
    open_chosen_drawer,
    pick_item,
    place_in_drawer_y,
    place_item,
    turn_hand_down,
)
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import top_down_grasps

PUT_PULLS = (0.20, 0.17, 0.14)
"""Pull distances the solver tries, longest first (RLBench put_item_in_drawer's waypoint2 pulls 0.2 m)."""


@register_task("ManiLong-PutItemInDrawer-v1", max_episode_steps=1200)
class PutItemInDrawerEnv(DrawerItemEnv):
    """
    **Task Description:**
    A chest of three drawers stands on the table, a 4 cm cube on its top. Open the chosen drawer, then pick the
    cube from the chest top and put it into that drawer (6 physical interactions: pre-grasp, grasp and pull of
    the handle; pre-grasp, grasp and place of the cube).

    **Randomizations:**
    - variation v in {bottom, middle, top} chooses the drawer;
    - the chest's pose, uniform in polar coordinates about the robot base's axis (layout in
      ``DrawerItemEnv``): centre 0.60 +- 0.02 m from the axis at a bearing of -0.70 +- 0.10 rad, drawer fronts
      facing the base turned by -0.70 rad +- pi/8 (RLBench's base rotation bounds), which leaves them facing
      about +y as RLBench's do; all drawers closed and at rest;
    - the cube stands on the chest top at a fixed spot of the chest frame, as in RLBench (which does not
      resample it): the corner nearest the robot, (-0.12, 0.13) from the top's centre (RLBench: (0.025, 0.025),
      out of the xArm7's top-down reach), edges aligned with the chest.

    **Success Conditions:**
    - the cube's centre lies inside the chosen drawer's interior (between its walls, from its floor up to its
      rim: ``drawer_interior`` in the drawer's link frame), wherever the drawer has slid. RLBench detects the
      cube in a 0.30 x 0.30 x 0.075 m box inside the drawer and has no "nothing grasped" or drawer-joint
      condition for this task; neither has this.
    """

    def _initial_item_pose(self, env_idx: torch.Tensor, chest: Pose) -> Pose:
        b = len(env_idx)
        local = torch.tensor([[*TOP_ITEM_XY, CHEST_TOP + CUBE_HALF + 1e-4]]).expand(b, -1)
        return Pose.create_from_pq(chest_to_world(chest, local), chest.q)

    def evaluate(self):
        inside = self.item_in_drawers()
        return dict(success=inside.gather(1, self.variation[:, None])[:, 0], item_in_drawer=inside)

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The chosen drawer opened (stages 0..3, OpenDrawer's, to 0.10 m), then the cube into it (3..6): its
        target is where the solver puts it, ``place_in_drawer_y`` for the drawer's opening, on its floor."""
        k = self.variation
        opening = self.drawer_openings().gather(1, k[:, None])[:, 0]
        front_inner = float(drawer_center(0)[1] + drawer_interior()[0][1])  # the same for the three drawers
        y = (front_inner + opening - CUBE_HALF - 0.02).clamp(max=PLACE_IN_DRAWER_Y)
        floors = torch.tensor([drawer_floor(i) for i in range(3)], device=y.device)
        local = torch.stack([torch.zeros_like(y), y, floors[k] + CUBE_HALF], -1)
        success = self.evaluate()["success"]
        return self._drawer_then_item_progress(chest_to_world(self.chest.pose, local), success, success)

    def near_misses(self) -> list[NearMiss]:
        """The chosen drawer out 0.2 m and the cube on its floor where the solver puts it, deep under the shell,
        or with the drawer out only 0.1 m (True); the cube 2.5 cm above its rim, beside it just clear of its
        side wall, or on the floor of the next drawer, also out 0.2 m (False). Each edit reads env 0's chosen
        drawer when it is made."""
        beside = drawer_interior()[0][0] + DRAWER_WALL + CUBE_HALF + 0.005  # x: the cube 5 mm clear of the wall

        def floor(k: int) -> float:
            return drawer_floor(k) + CUBE_HALF

        def put(local, openings: dict[int, float] | None = None):
            """Env 0's drawers out by ``openings`` (keyed by the place after the chosen one: 0 the chosen one;
            the chosen one 0.2 m by default) and its cube at ``local(chosen drawer)`` in the chest frame."""
            openings = openings or {0: 0.2}

            def edit(env: PutItemInDrawerEnv) -> None:
                k = int(env.variation[0])
                env._put_item({(k + i) % 3: v for i, v in openings.items()}, local(k))

            return edit

        return [
            NearMiss("cube_on_the_chosen_drawer_floor", put(lambda k: (0, place_in_drawer_y(k, 0.2), floor(k))), True),
            NearMiss(
                "cube_deep_in_the_chosen_drawer", put(lambda k: (0, drawer_center(k, 0.2)[1] - 0.12, floor(k))), True
            ),
            NearMiss(
                "cube_in_the_chosen_drawer_out_0.1m",
                put(lambda k: (0, place_in_drawer_y(k, 0.1), floor(k)), {0: 0.1}),
                True,
            ),
            NearMiss(
                "cube_2.5cm_above_the_chosen_drawer_rim",
                put(lambda k: (0, place_in_drawer_y(k, 0.2), drawer_center(k)[2] + DRAWER_HEIGHT / 2 + 0.025)),
                False,
            ),
            NearMiss(
                "cube_beside_the_chosen_drawer_clear_of_its_wall",
                put(lambda k: (beside, place_in_drawer_y(k, 0.2), floor(k))),
                False,
            ),
            NearMiss(
                "cube_in_the_next_drawer",
                put(lambda k: (0, place_in_drawer_y(k, 0.2), floor((k + 1) % 3)), {0: 0.2, 1: 0.2}),
                False,
            ),
        ]


@register_solver("ManiLong-PutItemInDrawer-v1")
def solve_put_item_in_drawer(env: PutItemInDrawerEnv, ex) -> None:
    """RLBench's waypoints: open the drawer with OpenDrawer's moves (pull 0.2 m, or 0.17 / 0.14 m where that
    is out of reach), release and back off; point the hand down; above the cube, down, close, lift; over the
    opened part of the drawer, down into it, release, up. The fingers close across the drawers (along the
    chest's x axis), so the hand's thin side passes the handles of the drawers above. Every move is a straight
    TCP line or screw motion where one exists, which keeps the episode deterministic."""
    state = env.task_state()
    yaw = across_drawers_yaw(state)
    drawer = state["drawer"]

    def above_drawer(pull: float):  # where the cube is carried to once the drawer is pulled out by ``pull``
        return top_down_grasps([*chest_point(state, (0.0, place_in_drawer_y(drawer, pull), 0.0))[:2], TRANSIT_Z], yaw)

    open_chosen_drawer(env, ex, PUT_PULLS, then=above_drawer)
    # up to the transit height in front of the chest, then across to above the cube
    turn_hand_down(env, ex, yaw, TRANSIT_Z)
    pick_item(ex, state["item"].p, yaw, TRANSIT_Z, TRANSIT_Z, "item")
    # the drawer may have slid less than the pull: place by where it is
    target = chest_point(state, (0.0, place_in_drawer_y(drawer, float(env.drawer_openings()[0, drawer])), 0.0))
    place_item(ex, env, target[:2], drawer_floor(drawer), yaw, "drawer")
