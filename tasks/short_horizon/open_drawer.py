"""ManiLong-OpenDrawer-v1: pull the chosen drawer of a chest of drawers open (RLBench ``open_drawer``)."""

from __future__ import annotations

import math

import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.tasks.base import NearMiss
from manilong_ms.tasks.drawer_scene import DrawerChestEnv, drawer_moves
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import yaw_quat
from manilong_ms.tasks.skills import feasible

CHEST_XY = (0.305, 0.0)
CHEST_XY_RANGE = (0.01, 0.12)  # half widths of the uniform chest position
CHEST_YAW = math.pi / 2  # turns RLBench's +y-facing drawer fronts to face -x, the robot
CHEST_YAW_RANGE = math.pi / 8  # RLBench's base_rotation_bounds
SUCCESS_OPENING = 0.15  # RLBench: JointCondition(drawer joint, 0.15)


@register_task("ManiLong-OpenDrawer-v1", max_episode_steps=500)
class OpenDrawerEnv(DrawerChestEnv):
    """
    **Task Description:**
    A chest of three drawers stands on the table with its drawer fronts facing the robot. Grasp the handle of
    the chosen drawer and pull the drawer open (3 physical interactions: pre-grasp, grasp, pull).

    **Randomizations:**
    - variation v in {bottom, middle, top} chooses the drawer;
    - the chest's yaw is uniform in pi/2 +- pi/8 (RLBench's base rotation bounds) and its centre uniform in
      x in [0.295, 0.315], y in [-0.12, 0.12]. RLBench centres the chest on the workspace with the drawer
      fronts facing +y, so its Panda pulls sideways; the xArm7 (base at (-0.45, 0, 0), about 0.65 m of reach)
      reaches the handle, the pre-grasp and the end of that 0.237 m sideways pull with a horizontal gripper in
      only about half of such placements clear of its rest pose, so the chest is turned by pi/2 to face the
      robot, which then pulls towards itself. It stands as far out as the table allows (the legs stay on it)
      because a pull that ends closer than about 0.3 m to the base folds the arm into itself;
    - all drawers start closed and at rest.

    **Success Conditions:**
    - the chosen drawer's prismatic joint is pulled out more than 0.15 m (RLBench's
      ``JointCondition(drawer_joint, 0.15)``; the joints start at 0).
    """

    level = "SH"
    num_interactions = 3
    in_slice = True

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        xy = torch.tensor(CHEST_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(CHEST_XY_RANGE)
        yaw = CHEST_YAW + (2 * torch.rand(b) - 1) * CHEST_YAW_RANGE
        self._place_chest(Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(yaw)))

    def evaluate(self):
        opening = self.drawer_openings().gather(1, self.variation[:, None])[:, 0]
        return dict(success=opening > SUCCESS_OPENING, opening=opening)

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """0 before the chosen drawer's handle is grasped (distance: the TCP to the handle bar), 1 grasped (the
        pull left to 0.15 m), 2 grasped and within 3 cm of it, 3 success (0)."""
        grasped = self.agent.grasped(self.drawers).gather(1, self.variation[:, None])[:, 0]
        return self._drawer_progress(SUCCESS_OPENING, grasped)

    def near_misses(self) -> list[NearMiss]:
        """The chosen drawer 0.2 m out and 10 % past the 0.15 m threshold; 10 % short of it; the next drawer out
        0.2 m instead; both other drawers out 0.2 m. Each edit reads env 0's chosen drawer when it is made."""

        def pull(openings: dict[int, float]):
            """Env 0's drawers out by ``openings``, keyed by the place after the chosen one (0 the chosen one)."""
            return lambda env: env._set_openings({(int(env.variation[0]) + i) % 3: v for i, v in openings.items()})

        return [
            NearMiss("chosen_drawer_out_0.2m", pull({0: 0.2}), True),
            NearMiss("chosen_drawer_10pct_past_the_threshold", pull({0: 1.1 * SUCCESS_OPENING}), True),
            NearMiss("chosen_drawer_10pct_short_of_the_threshold", pull({0: 0.9 * SUCCESS_OPENING}), False),
            NearMiss("next_drawer_out_0.2m", pull({1: 0.2}), False),
            NearMiss("both_other_drawers_out_0.2m", pull({1: 0.2, 2: 0.2}), False),
        ]


@register_solver("ManiLong-OpenDrawer-v1")
def solve_open_drawer(env: OpenDrawerEnv, ex) -> None:
    """RLBench's waypoints: pre-grasp 8.7 cm in front of the handle, onto the handle and close, pull 0.237 m
    straight out (linear, ignoring collisions), open. Of the two grasp flips it takes the first whose moves can
    all be straight TCP lines, so that the arm does not take an arbitrary RRT-Connect path near or holding the
    drawer when straight ones exist."""
    candidates = [drawer_moves(env, flip) for flip in (False, True)]
    moves = next((m for m in candidates if feasible(ex.planner, ex.qpos(), m, straight=True)), candidates[0])
    for move in moves:
        ex.move(move.pose, collision=move.collision, linear=move.linear, label=move.label)
        if move.label == "grasp":
            ex.close_gripper(label="close")
    ex.open_gripper(label="release")
