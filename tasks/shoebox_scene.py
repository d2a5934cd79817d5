"""The shoebox scene shared by PutShoesInBox and TakeShoesOutOfBox: the box with its hinged lid and the two shoes
(``ShoeboxEnv``: the layout, the lid's angle, the success volumes, planning boxes, task state, near-miss edits),
and the solver moves both tasks make (push the lid open by a tab, pick a shoe up across its middle and put it
down in a slot).

**Layout** (box frame, see ``assets/shoebox.py``). The box stands with its front towards the robot, its centre
uniformly in x in [0.0, 0.06], y in [-0.02, 0.02], its yaw uniform in [-pi/8, -4 deg] (``BOX_TURN``; RLBench's base
yaw range is [-pi/8, pi/8], its position is not known). The hand that pushes a tab points into the box, level with
its top, and no arm configuration puts it there without meeting itself where it points within about 9 deg of the
line from the robot's base: the left tab (+y) once the box turns anticlockwise by 1-6 deg (by where it stands), the
right one likewise clockwise. The solver takes the left tab when it can, and a policy repeating a demo repeats the
demo's tab; turned only clockwise, the left tab is in reach in every layout (60 of 60 sampled, with the whole push;
turned either way, 18 of 30). The xArm7 reaches about 0.65 m with the hand pointing down: the box's front is
0.33-0.39 m from the robot's base axis, near enough for the far shoe's slot beside the box to be reached at the
largest yaws (at x 0.1 the hand could not lift it) and far enough for a tab to be pushed along its whole arc
(nearer, the arm cannot fold to reach under it). Slots:

- in the box (``IN_BOX``): the two shoes side by side, head to toe, their length along the box's depth, 5.2 cm
  either side of its centre line (the hand, 20 cm along its closing axis, fits between the side walls over
  either one);
- on the table (``ON_TABLE``): either side of the box, their length along its width, toes pointing away from it,
  their centres 0.31 m from the box's centre line and 6 cm to its front.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
import sapien
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.shoebox import (
    BOX_HEIGHT,
    FLOOR_TOP,
    HINGE,
    INNER_HALF,
    LID_LIMITS,
    SHOE_SIDES,
    TAB_RADIUS,
    TAB_Y,
    base_boxes,
    build_shoe,
    build_shoebox,
    lid_boxes,
    shoe,
)
from manilong_ms.tasks.base import ManiLongEnv, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.edits import hold_in_gripper, put_at_rest, set_joints_at_rest
from manilong_ms.tasks.sampling import top_down_grasps, yaw_of, yaw_quat
from manilong_ms.tasks.skills import Move, aim_held_turned, choose_feasible, go, side_grasp_quat
from manilong_ms.tasks.solver import SolverExecutor, SolverFailed

BOX_XY = (0.03, 0.0)
BOX_XY_RANGE = (0.03, 0.02)  # half widths of the uniform box position
BOX_TURN = (math.radians(4), math.pi / 8)
"""the box turns clockwise (seen from above) by an angle uniform in this range"""
IN_BOX = ((0.0, 0.052, 0.0), (0.0, -0.052, math.pi))
"""the slots in the box: (x, y, yaw) in the box frame of shoe 1 (the left shoe) and shoe 2 (head to toe)"""
ON_TABLE = ((-0.06, 0.31, math.pi / 2), (-0.06, -0.31, -math.pi / 2))
"""the slots on the table beside the box: (x, y, yaw) in the box frame, toes pointing away from the box"""
LID_OPENED = math.radians(100)
"""the lid counts as opened past this angle (past vertical it falls back onto its open limit)"""
LID_PUSH = math.radians(108)  # the solver pushes the tab up to here
OUT_X = (-0.2, 0.15)
OUT_Y = (0.2, 0.45)
OUT_TOP = 0.1
"""the out-of-box volume (box frame): either side of the box, x in ``OUT_X``, |y| in ``OUT_Y``, up to ``OUT_TOP``
over the table (RLBench's ``success_out_box`` is not known)"""

FINGERTIP = 0.0095  # the closed fingertips reach this far past the TCP along the hand
FINGER_HALF_WIDTH = 0.00875  # the fingertips' half width across the closing axis
PUSH_STEP = math.radians(10)
PRE_PUSH = 0.05  # the approach under the tab starts this far in front of it, and 1 cm lower
PUSH_RETREAT = 0.07  # back from the opened lid along the hand, then down
TRANSIT_Z = 0.23  # a carried shoe's TCP height: its underside 4 cm over the box's rim
ABOVE_GRASP = 0.1  # the approach to a shoe's grasp starts this far over it
RELEASE_GAP = 0.006  # a shoe is let go with its underside this far over where it rests
CLOSED_OPENING = 0.01  # m: the fingers are closed when they are nearer than this


class ShoeboxEnv(ManiLongEnv):
    """The shoebox (``build_shoebox``) and the shoes ``shoe1`` (left) and ``shoe2`` (right) on the table: the
    lid's angle, which shoes are in the box or out of it on the table, planning boxes and task state. The base of
    the two shoebox tasks, not a task itself."""

    level = "LH-2"
    num_interactions = 9
    variation_names = ("two_shoes",)
    interchangeable = ("shoe[12]",)

    def _load_task(self, options: dict):
        self.box = build_shoebox(self.scene, "shoebox")
        self.lid = self.box.links_map["shoebox_lid"]
        self.shoes = [build_shoe(self.scene, f"shoe{k + 1}", side) for k, side in enumerate(SHOE_SIDES)]
        coms = [shoe(side).center_of_mass for side in SHOE_SIDES]
        self.shoe_coms = torch.tensor(np.array(coms), dtype=torch.float32, device=self.device)  # (2, 3)
        grasps = [shoe(side).grasp for side in SHOE_SIDES]
        self.shoe_grasps = torch.tensor(np.array(grasps), dtype=torch.float32, device=self.device)  # (2, 3)

    # ------------------------------------------------------------------------------------------- layout
    def _place_box(self, b: int) -> Pose:
        """Puts the box of the ``b`` envs being reset at a sampled pose, lid closed, at rest; returns the poses."""
        xy = torch.tensor(BOX_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(BOX_XY_RANGE)
        pose = Pose.create_from_pq(
            torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(-torch.empty(b).uniform_(*BOX_TURN))
        )
        self.box.set_pose(pose)
        self.box.set_qpos(torch.zeros(b, 1))
        self.box.set_qvel(torch.zeros(b, 1))
        return pose

    def _place_shoes(
        self,
        box: Pose,
        slots: Sequence[tuple[float, float, float]],
        xy_range: tuple[float, float],
        yaw_range: float,
        z: float,
    ) -> None:
        """Puts the shoes of the envs being reset at rest, upright on a surface ``z`` over the table, at their
        ``slots`` (box frame) shifted uniformly by up to ``xy_range`` and turned by up to ``yaw_range``."""
        b = len(box.p)
        for shoe_actor, (x, y, yaw) in zip(self.shoes, slots, strict=True):
            local = torch.tensor([x, y]) + (2 * torch.rand(b, 2) - 1) * torch.tensor(xy_range)
            turn = yaw + (2 * torch.rand(b) - 1) * yaw_range
            offset = Pose.create_from_pq(torch.cat([local, torch.full((b, 1), z)], -1), yaw_quat(turn))
            shoe_actor.set_pose(box * offset)
            shoe_actor.set_linear_velocity(torch.zeros(b, 3))
            shoe_actor.set_angular_velocity(torch.zeros(b, 3))

    # ------------------------------------------------------------------------------------------- state
    def lid_angle(self) -> torch.Tensor:
        """How far the lid is open, (num_envs,) in radians: 0 closed, 2.37 resting open past vertical."""
        return self.box.get_qpos()[:, 0]

    def shoe_centers(self) -> torch.Tensor:
        """(num_envs, 2, 3): the shoes' centres of mass in the world."""
        return torch.stack(
            [points_to_world(s.pose, self.shoe_coms[k : k + 1])[:, 0] for k, s in enumerate(self.shoes)], 1
        )

    def shoes_in_box(self) -> torch.Tensor:
        """(num_envs, 2): whether each shoe's centre of mass is inside the box: within its inner walls, over its
        floor and under its rim."""
        local = points_in_frame(self.box.pose, self.shoe_centers())
        half = torch.tensor(INNER_HALF, device=self.device)
        return (local[..., :2].abs() <= half).all(-1) & (local[..., 2] >= FLOOR_TOP) & (local[..., 2] <= BOX_HEIGHT)

    def shoes_out_of_box(self) -> torch.Tensor:
        """(num_envs, 2): whether each shoe's centre of mass is in the out-of-box volume on the table either side
        of the box (``OUT_X``, ``OUT_Y``, ``OUT_TOP``)."""
        local = points_in_frame(self.box.pose, self.shoe_centers())
        x, y = local[..., 0], local[..., 1].abs()
        return (x >= OUT_X[0]) & (x <= OUT_X[1]) & (y >= OUT_Y[0]) & (y <= OUT_Y[1]) & (local[..., 2] <= OUT_TOP)

    def grasped(self) -> torch.Tensor:
        """(num_envs, 3): whether the gripper holds each shoe and the lid."""
        return self.agent.grasped([*self.shoes, self.lid])

    def box_point(self, local: Sequence[Sequence[float]]) -> torch.Tensor:
        """Box-frame points (n, 3) in every env's world frame, (num_envs, n, 3)."""
        return points_to_world(self.box.pose, torch.as_tensor(local, dtype=torch.float32, device=self.device))

    def grasp_points(self) -> torch.Tensor:
        """(num_envs, 2, 3): where the solver's TCP grasps each shoe, in the world."""
        return torch.stack(
            [points_to_world(s.pose, self.shoe_grasps[k : k + 1])[:, 0] for k, s in enumerate(self.shoes)], 1
        )

    def progress(
        self, placed: torch.Tensor, targets: Sequence[tuple[float, float, float]], surface: float
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The stages and distances of both tasks (``stage_progress``), from which shoes are ``placed`` (num_envs,
        2) and where each belongs (box-frame slots ``targets`` on a surface ``surface`` over the table): the lid 0
        before it is lifted (distance: the TCP to the nearer tab), 1 lifted (the arc left to ``LID_OPENED`` at the
        tabs' radius), 2 past vertical, 3 opened past ``LID_OPENED``; then 3 per shoe placed and not held, plus,
        for the next one: 0 before one is grasped (the TCP to the nearest unplaced shoe's grasp point), 1 one held
        (its centre of mass to where it rests in its slot), 2 held where it belongs; 9 success (0), 8 at most
        otherwise. Once a shoe is held or placed the lid has done its part, whatever its angle now."""
        grasped = self.grasped()
        held = grasped[:, :2]
        angle = self.lid_angle()
        tcp = self.agent.tcp.pose.p
        tabs = self.box_point([[HINGE[0] - TAB_RADIUS, y, HINGE[2]] for y in (TAB_Y, -TAB_Y)])
        lid_stages = torch.where(
            angle >= LID_OPENED, 3.0, torch.where(angle >= math.pi / 2, 2.0, torch.where(angle >= 0.05, 1.0, 0.0))
        )
        arc = (LID_OPENED - angle).clamp(min=0.0) * TAB_RADIUS
        to_tab = torch.linalg.norm(tcp[:, None] - tabs, dim=-1).min(-1).values
        lid_distance = torch.where(angle >= 0.05, arc, to_tab)
        done = placed & ~held
        n = done.sum(-1)
        to_grasp = torch.linalg.norm(tcp[:, None] - self.grasp_points(), dim=-1).masked_fill(done, torch.inf)
        to_next = to_grasp.min(-1).values.nan_to_num(posinf=0.0)
        com_z = float(self.shoe_coms[:, 2].mean())
        slots = self.box_point([[x, y, surface + com_z] for x, y, _ in targets])  # (n, 2, 3)
        rows = torch.arange(self.num_envs, device=self.device)
        carried = held.float().argmax(-1)
        to_slot = torch.linalg.norm(self.shoe_centers()[rows, carried] - slots[rows, carried], dim=-1)
        carrying = held.any(-1)
        there = carrying & placed[rows, carried]
        shoe_stages = 3.0 + (3 * n + torch.where(carrying, torch.where(there, 2, 1), 0)).float()
        success = placed.all(-1) & ~grasped.any(-1)
        shoe_phase = (angle >= LID_OPENED) | carrying | placed.any(-1)
        stages = torch.where(success, 9.0, torch.where(shoe_phase, shoe_stages.clamp(max=8.0), lid_stages))
        distance = torch.where(shoe_phase, torch.where(carrying, to_slot, to_next), lid_distance)
        return stages, torch.where(success, 0.0, distance)

    # ------------------------------------------------------------------------------------------- planning
    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        box = np_pose(self.box, env_index)
        boxes = [Box(f"shoebox_{part}", half, box * sapien.Pose(p=c)) for part, half, c in base_boxes()]
        lid = np_pose(self.lid, env_index)
        boxes += [Box(f"shoebox_lid_{part}", half, lid * sapien.Pose(p=c)) for part, half, c in lid_boxes()]
        for s, side in zip(self.shoes, SHOE_SIDES, strict=True):
            lo, hi = shoe(side).bounds
            center = sapien.Pose(p=((lo + hi) / 2).tolist())
            boxes.append(Box(s.name, tuple(((hi - lo) / 2).tolist()), np_pose(s, env_index) * center))
        return super().planning_obstacles(env_index) + boxes

    def lid_obstacles(self) -> tuple[str, ...]:
        return tuple(f"shoebox_lid_{part}" for part, _, _ in lid_boxes())

    def task_state(self) -> dict:
        """Env 0's box pose, the lid's angle, its hinge point and axis (world), and the shoes' poses."""
        box = np_pose(self.box)
        return dict(
            box=box,
            lid_angle=float(self.lid_angle()[0]),
            hinge=(box * sapien.Pose(p=list(HINGE))).p,
            hinge_axis=box.to_transformation_matrix()[:3, 1],
            shoes=[np_pose(s) for s in self.shoes],
        )

    # ------------------------------------------------------------------------------------------- edits
    def _set_lid(self, angle: float) -> None:
        """Env 0's lid at ``angle`` rad, at rest."""
        set_joints_at_rest(self.box, {0: angle})

    def _put_shoe(self, k: int, x: float, y: float, z: float, yaw: float = 0.0) -> None:
        """Env 0's shoe ``k`` at rest, upright with its underside at (``x``, ``y``, ``z``) in the box frame, turned
        by ``yaw`` from the box's x."""
        put_at_rest(self.shoes[k], self.box, (x, y, z), (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)))

    def _hold_shoe(self, k: int, x: float, y: float, z: float, yaw: float = 0.0) -> None:
        """Env 0's shoe ``k`` at (``x``, ``y``, ``z``, ``yaw``) in the box frame (``_put_shoe``), with the lid open,
        held by the gripper where the solver grasps it (``hold_in_gripper``: a probe of "nothing grasped")."""
        self._set_lid(LID_LIMITS[1])
        self._put_shoe(k, x, y, z, yaw)
        pose = np_pose(self.shoes[k])
        grasps = top_down_grasps((pose * sapien.Pose(p=list(shoe(SHOE_SIDES[k]).grasp))).p, yaw_of(pose.q))
        name = self.shoes[k].name
        hold_in_gripper(
            self, grasps, lambda: self._put_shoe(k, x, y, z, yaw), lambda box: box.name == name, f"the {name} grasp"
        )


# ------------------------------------------------------------------------------------------------ solver moves
def _lid_point(state: dict, angle: float, y: float) -> np.ndarray:
    """The middle of the underside of the tab at box-frame ``y`` with the lid at ``angle`` (world)."""
    box = state["box"]
    local = [HINGE[0] - TAB_RADIUS * math.cos(angle), y, HINGE[2] + TAB_RADIUS * math.sin(angle)]
    return (box * sapien.Pose(p=local)).p


def push_lid_open(env: ShoeboxEnv, ex: SolverExecutor) -> None:
    """Open the lid by pushing a tab up along the hinge's arc (RLBench's path, whose waypoints are not known): the
    hand level and pointing into the box, the fingertips' top edge in front of the tab, where the fingers close
    (the approach comes first, as in every interaction of a demonstration), then under the tab, onto its
    underside, then along the arc about the hinge, the hand keeping its orientation (the tab rests on the
    fingertips' top edge all the way), to ``LID_PUSH``, past vertical, where the lid falls back onto its open
    limit; back off along the hand and down, the fingers still closed for the transit that follows (raises
    ``SolverFailed`` if the lid did not stay open). Of the two tabs and the hand's two flips about its axis it
    takes the first whose moves are all straight TCP lines."""
    state = env.task_state()
    box = state["box"]
    rot = box.to_transformation_matrix()[:3, :3]
    into, up = rot[:, 0], np.array([0.0, 0.0, 1.0])
    corner = FINGERTIP * into + FINGER_HALF_WIDTH * up  # the fingertips' top front edge from the TCP
    lid = env.lid_obstacles()
    n = math.ceil(LID_PUSH / PUSH_STEP)
    candidates = []
    for y, sign in itertools.product((TAB_Y, -TAB_Y), (1.0, -1.0)):
        q = side_grasp_quat(into, sign * rot[:, 1])
        under = _lid_point(state, 0.0, y) - corner - [0.0, 0.0, 0.002]
        arc = [sapien.Pose(_lid_point(state, LID_PUSH * i / n, y) - corner, q) for i in range(1, n + 1)]
        back = arc[-1].p - PUSH_RETREAT * into - [0.0, 0.0, PUSH_RETREAT]
        candidates.append(
            [
                Move("in_front_of_tab", sapien.Pose(under - PRE_PUSH * into - [0.0, 0.0, 0.01], q)),
                Move("under_tab", sapien.Pose(under, q), linear=True, ignore=lid),
                *(Move(f"push_lid_{i + 1}", pose, linear=True, ignore=lid) for i, pose in enumerate(arc)),
                Move("retreat_lid", sapien.Pose(back, q), linear=True, ignore=lid),
            ]
        )
    k, straight_lines = choose_feasible(ex, candidates)
    for i, move in enumerate(candidates[k]):
        if i == 1:  # in front of the tab: an approach, then the fingers close, for demos to decompose
            ex.close_gripper(label="close_for_lid")
        collision = move.collision and not move.ignore
        ex.move(move.pose, collision=collision, linear=move.linear or straight_lines, label=move.label)
    angle = float(env.lid_angle()[0])
    if angle < LID_OPENED:
        raise SolverFailed(f"push_lid: the lid fell back to {math.degrees(angle):.0f} deg")


def move_shoe(env: ShoeboxEnv, ex: SolverExecutor, k: int, slot: tuple[float, float, float], z: float) -> None:
    """Shoe ``k`` to the box-frame ``slot`` (x, y, yaw) on a surface ``z`` over the table: the fingers closed (the
    planner's are: open ones clipped the box's wall on a planned move), over it; open, top-down across its middle
    (its grasp point, the fingers closing across it) and close; straight up to ``TRANSIT_Z``; carried (checked
    against the box and the other shoe) over the slot, turned to its yaw or the half turn from it (the slot holds
    the shoe either way round); straight down until its underside is ``RELEASE_GAP`` over the surface; open;
    straight back up. Of the grasp's two flips it takes the first whose approach, grasp and lift are straight TCP
    lines (a lift across a wrist singularity jumps). The moves after the grasp put the shoe, not the TCP, where it
    belongs."""
    state = env.task_state()
    name = env.shoes[k].name
    pose = state["shoes"][k]
    grasp = (pose * sapien.Pose(p=list(shoe(SHOE_SIDES[k]).grasp))).p
    candidates = [
        [
            Move(f"above_{name}", sapien.Pose(at.p + [0.0, 0.0, ABOVE_GRASP], at.q)),
            Move(f"grasp_{name}", at, collision=False, linear=True),
            Move(f"lift_{name}", sapien.Pose([*at.p[:2], TRANSIT_Z], at.q), collision=False, linear=True),
        ]
        for at in top_down_grasps(grasp, yaw_of(pose.q))
    ]
    chosen, _ = choose_feasible(ex, candidates)
    above, down, up = candidates[chosen]
    if float(env.agent.gripper_opening[0]) > CLOSED_OPENING:
        ex.close_gripper(label=f"close_for_{name}_transit")
    go(ex, [above.pose], label=above.label)  # a straight line where one is clear of the box, else a free path
    ex.open_gripper(label=f"open_for_{name}")
    ex.move(down.pose, linear=True, collision=False, label=down.label)
    ex.close_gripper(label=f"close_{name}")
    ex.move(up.pose, linear=True, collision=False, label=up.label)
    box = state["box"]
    x, y, slot_yaw = slot
    target = (box * sapien.Pose(p=[x, y, z])).p  # the shoe's origin (its underside's centre) there
    hanging = float(np_pose(env.agent.tcp).p[2] - np_pose(env.shoes[k]).p[2])
    turn = (yaw_of(box.q) + slot_yaw - yaw_of(np_pose(env.shoes[k]).q) + math.pi) % (2 * math.pi) - math.pi
    turns = sorted([turn, turn - math.copysign(math.pi, turn)], key=abs)
    over = aim_held_turned(ex, env.shoes[k], [*target[:2], TRANSIT_Z - hanging], turns)
    ex.move(over, carried=(name,), label=f"over_slot_{name}")
    here = np_pose(env.agent.tcp)
    drop = float(np_pose(env.shoes[k]).p[2]) - target[2] - RELEASE_GAP  # as the shoe hangs in the hand now
    low = sapien.Pose([*here.p[:2], here.p[2] - drop], here.q)
    ex.move(low, linear=True, collision=False, label=f"lower_{name}")
    ex.open_gripper(label=f"release_{name}")
    ex.move(sapien.Pose([*low.p[:2], TRANSIT_Z], low.q), linear=True, collision=False, label=f"retreat_{name}")
