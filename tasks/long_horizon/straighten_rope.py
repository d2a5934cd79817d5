"""ManiLong-StraightenRope-v1: drag the rope's tail, then its head, into their zones (RLBench ``straighten_rope``)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import sapien
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.assets.primitives import outline_bars
from manilong_ms.assets.rope import (
    LENGTH,
    NUM_SEGMENTS,
    SEGMENT_HALF,
    build_rope,
    chain_poses,
    flat_qpos,
    segments,
)
from manilong_ms.tasks.base import ROBOT_BASE, ManiLongEnv, NearMiss, np_pose, points_in_frame
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import top_down_grasps, yaw_of, yaw_quat
from manilong_ms.tasks.skills import aim_held, release_and_retreat, top_down_grasp

ZONE_HALF = (0.05, 0.03)  # RLBench's detectors: 10 cm across the rope, 6 cm along it
ZONE_TOP = 0.018  # a segment's centre above this is not in its zone (lifted)
ZONE_GAP = 0.37  # between the zone centres: 1.4 cm less than the straight rope's end centres (RLBench: 0.4 cm more)
TASK_CENTRE_LOW, TASK_CENTRE_HIGH = (-0.12, -0.04), (-0.02, 0.04)
TASK_YAW = math.pi / 6  # the zones' axis within +-30 degrees of the y axis, the tail's zone on either side
CHORD_RANGE = (0.12, 0.29)  # tail to head at reset: crumpled (straight: LENGTH, 0.384 m)
CHORD_TURN = math.pi / 4  # the chord within +-45 degrees of the zones' axis, the tail towards its zone
WAVE_AMPLITUDE = 0.3  # rad: the bends are three sine waves along the rope, amplitudes up to 0.3, 0.15 and 0.1
END_TAPER = 4  # knots: the bends grow from a quarter to full over the first four knots from either end
SELF_CLEARANCE = 0.021  # between the centres of segments that are not neighbours, at reset
FINGER_CLEARANCE = (0.025, 0.055)  # in an end's frame (along, across), no other segment's centre: open fingers
ZONE_CLEARANCE = 0.02  # the ends start at least this far outside their zones
WORKSPACE_LOW, WORKSPACE_HIGH = (-0.24, -0.32), (0.16, 0.32)
MAX_REACH = 0.62  # from the robot base's axis, every segment at reset
GRASP_Z = SEGMENT_HALF[2] * 2 + 0.0005  # TCP height: fingertips 1 mm above the table (TCP 9.5 mm above them)
ABOVE_Z = 0.08
TAIL_OUTSET = 0.02  # m beyond its zone's centre, away from the head: the head's drag pulls the tail back 1-3 cm
HEAD_INSET = 0.01  # m short of its zone's centre: letting go, the head springs back about 1 cm
LIFT = 0.05
CANDIDATES = 64


def _layout_ok(
    world: torch.Tensor, yaw: torch.Tensor, chord: torch.Tensor, centre: torch.Tensor, psi: torch.Tensor
) -> torch.Tensor:
    """Which candidate layouts (segment centres (n, C, S, 2) and yaws (n, C, S) in the world, tail-to-head ``chord``
    lengths (n, C)) meet the randomizations' constraints for zones about ``centre`` (n, 2) turned by ``psi`` (n,),
    (n, C)."""
    s = NUM_SEGMENTS
    gap = torch.cdist(world, world)
    index = torch.arange(s)
    apart = (index[:, None] - index[None]).abs()
    ok = (chord >= CHORD_RANGE[0]) & (chord <= CHORD_RANGE[1])
    ok &= (gap + (apart < 2) * 1.0 >= SELF_CLEARANCE).flatten(-2).all(-1)
    for end in (0, s - 1):  # no segment but the end's neighbour where the open fingers go down beside it
        rel = world - world[..., end : end + 1, :]
        c, sn = torch.cos(yaw[..., end : end + 1]), torch.sin(yaw[..., end : end + 1])
        x, y = c * rel[..., 0] + sn * rel[..., 1], -sn * rel[..., 0] + c * rel[..., 1]
        ok &= ((x.abs() >= FINGER_CLEARANCE[0]) | (y.abs() >= FINGER_CLEARANCE[1]) | (apart[end] < 2)).all(-1)
    low, high = torch.tensor(WORKSPACE_LOW), torch.tensor(WORKSPACE_HIGH)
    ok &= ((world >= low) & (world <= high)).flatten(-2).all(-1)
    base = torch.tensor(ROBOT_BASE.p[:2], dtype=torch.float32)
    ok &= (torch.linalg.norm(world - base, dim=-1) <= MAX_REACH).all(-1)
    for side, end in ((1.0, 0), (-1.0, s - 1)):
        zone = centre + side * ZONE_GAP / 2 * torch.stack([-torch.sin(psi), torch.cos(psi)], -1)
        rel = world[..., end, :] - zone[:, None]
        c, sn = torch.cos(psi)[:, None], torch.sin(psi)[:, None]
        x, y = c * rel[..., 0] + sn * rel[..., 1], -sn * rel[..., 0] + c * rel[..., 1]
        ok &= (x.abs() >= ZONE_HALF[0] + ZONE_CLEARANCE) | (y.abs() >= ZONE_HALF[1] + ZONE_CLEARANCE)
    return ok


@register_task("ManiLong-StraightenRope-v1", max_episode_steps=1000)
class StraightenRopeEnv(ManiLongEnv):
    """
    **Task Description:**
    A crumpled rope of 18 links lies on the table between two zones outlined in green. Drag its tail (the pink end)
    into the tail's zone, then its head (the red end) into the head's zone, which straightens it: the zones'
    centres are 0.37 m apart, 1.4 cm less than the straight rope (6 physical interactions: pre-grasp, grasp and
    drag of the tail; pre-grasp, grasp and drag of the head).

    **Randomizations:**
    - the zones' frame: centre uniform in x [-0.12, -0.02], y [-0.04, 0.04], its axis (from the head's zone to the
      tail's) turned from +y by a yaw uniform in +-30 degrees and by pi half of the time (RLBench turns its base by
      any yaw; the xArm7 reaches the zones in these);
    - the rope's shape (RLBench lays one fixed S-curve): the bend at each knot a sum of three sine waves along the
      rope with random phases and amplitudes up to 0.3, 0.15 and 0.1 rad, growing from a quarter to full over the
      four knots nearest either end (a hook at an end would not unfold when the end is dragged); tail to head
      12-29 cm; no two segments that are not neighbours closer than 2.1 cm (centres), and no segment but its
      neighbour within 2.5 cm along and 5.5 cm across either end (where the open fingers go down);
    - its placement: the tail-to-head chord within +-45 degrees of the zones' axis, pointing from the tail's zone
      to the head's, its midpoint within +-6 cm across and +-4 cm along the axis of the zones' centre; every segment
      in x [-0.24, 0.16], y [-0.32, 0.32] and within 0.62 m of the robot base's axis; each end at least 2 cm
      outside its zone.

    **Success Conditions:**
    - the tail's centre lies inside the tail's zone and the head's inside the head's: 10 x 6 cm rectangles (6 cm
      along the zones' axis), up to 1.8 cm above the table (RLBench's detectors; it asks that each end link
      overlaps its detector, here its centre must be inside). As in RLBench there is no "nothing grasped" condition.
    """

    level = "LH-1"
    num_interactions = 6
    symmetries = {"rope_*": 2}

    def _load_task(self, options: dict):
        self.rope = build_rope(self.scene)
        self.segments = segments(self.rope)
        self.tail, self.head = self.segments[0], self.segments[-1]
        self.zones = [self._build_zone(name) for name in ("tail_zone", "head_zone")]

    def _build_zone(self, name: str):
        builder = self.scene.create_actor_builder()
        look = sapien.render.RenderMaterial(base_color=[0.2, 0.75, 0.3, 1.0])
        for centre, half in outline_bars(ZONE_HALF):
            builder.add_box_visual(sapien.Pose(centre), half, material=look)
        builder.initial_pose = sapien.Pose()
        return builder.build_kinematic(name=name)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        low, high = torch.tensor(TASK_CENTRE_LOW), torch.tensor(TASK_CENTRE_HIGH)
        centre = low + torch.rand(b, 2) * (high - low)
        psi = (torch.rand(b) * 2 - 1) * TASK_YAW + math.pi * (torch.rand(b) < 0.5)
        for zone, side in zip(self.zones, (1.0, -1.0), strict=True):
            xy = centre + side * ZONE_GAP / 2 * torch.stack([-torch.sin(psi), torch.cos(psi)], -1)
            zone.set_pose(Pose.create_from_pq(torch.cat([xy, torch.zeros(b, 1)], -1), yaw_quat(psi)))
        root_xy, root_yaw, bends = self._sample_layouts(centre, psi)
        self._lay_rope(env_idx, root_xy, root_yaw, bends)

    def _sample_layouts(self, centre: torch.Tensor, psi: torch.Tensor):
        """Root (tail) positions (b, 2), yaws (b,) and knot bends (b, NUM_SEGMENTS - 1) of crumpled ropes as the
        docstring's randomizations say, by rejection among ``CANDIDATES`` random shapes per env and round."""
        b, k = len(psi), NUM_SEGMENTS - 1
        out_xy, out_yaw, out_bends = torch.zeros(b, 2), torch.zeros(b), torch.zeros(b, k)
        todo = torch.arange(b)
        waves = torch.arange(1, 4, dtype=torch.float32)
        along = (torch.arange(k) + 0.5) / k
        # the three knots nearest each end bend a quarter, a half and three quarters as much: no hook at an end
        taper = torch.minimum(torch.arange(k) + 1.0, k - torch.arange(k).float()).clamp(max=END_TAPER) / END_TAPER
        axis_of = torch.stack([torch.sin(psi), -torch.cos(psi)], -1)  # tail's zone to head's
        for _ in range(100):
            if len(todo) == 0:
                return out_xy, out_yaw, out_bends
            n = len(todo)
            amplitude = (torch.rand(n, CANDIDATES, 3, 1) * 2 - 1) * WAVE_AMPLITUDE / waves[:, None]
            phase = torch.rand(n, CANDIDATES, 3, 1) * 2 * math.pi
            bends = (amplitude * torch.sin(math.pi * waves[:, None] * along + phase)).sum(-2)
            bends = bends * taper
            local, local_yaw = chain_poses(bends)  # (n, C, S, 2), tail at the origin along +x
            chord = local[..., -1, :] - local[..., 0, :]
            axis = axis_of[todo][:, None]
            turn = (torch.rand(n, CANDIDATES) * 2 - 1) * CHORD_TURN
            heading = torch.atan2(axis[..., 1], axis[..., 0]) + turn
            rotation = heading - torch.atan2(chord[..., 1], chord[..., 0])
            offset = (torch.rand(n, CANDIDATES, 2) * 2 - 1) * torch.tensor([0.06, 0.04])
            across = torch.stack([-axis[..., 1], axis[..., 0]], -1)
            mid = centre[todo][:, None] + offset[..., :1] * across + offset[..., 1:] * axis
            c, s = torch.cos(rotation)[..., None], torch.sin(rotation)[..., None]
            rel = local - (local[..., :1, :] + local[..., -1:, :]) / 2
            world = mid[..., None, :] + torch.stack(
                [c * rel[..., 0] - s * rel[..., 1], s * rel[..., 0] + c * rel[..., 1]], -1
            )
            yaw = local_yaw + rotation[..., None]
            ok = _layout_ok(world, yaw, torch.linalg.norm(chord, dim=-1), centre[todo], psi[todo])
            found = ok.any(-1)
            pick = ok.float().argmax(-1)
            rows = torch.arange(n)
            done = todo[found]
            out_xy[done] = world[rows, pick][found][:, 0]
            out_yaw[done] = yaw[rows, pick][found][:, 0]
            out_bends[done] = bends[rows, pick][found]
            todo = todo[~found]
        raise RuntimeError(f"{self.task_id}: no rope layout found for {len(todo)} envs")

    def _lay_rope(
        self,
        env_idx: torch.Tensor,
        root_xy: torch.Tensor,
        root_yaw: torch.Tensor,
        bends: torch.Tensor,
        lift: float = 0.0,
    ):
        """The rope of the envs ``env_idx`` flat and at rest, on the table or ``lift`` above it: its tail at
        ``root_xy`` turned by ``root_yaw`` with ``bends`` at the knots."""
        b = len(env_idx)
        p = torch.cat([root_xy, torch.full((b, 1), SEGMENT_HALF[2] + lift)], -1)
        self.rope.set_root_pose(Pose.create_from_pq(p, yaw_quat(root_yaw)))
        self.rope.set_qpos(flat_qpos(bends))
        self.rope.set_qvel(torch.zeros(b, self.rope.max_dof))
        self.rope.set_root_linear_velocity(torch.zeros(b, 3))
        self.rope.set_root_angular_velocity(torch.zeros(b, 3))

    # ------------------------------------------------------------------ success
    def ends_in_zones(self) -> torch.Tensor:
        """Whether the tail's and the head's centres lie in their zones, (num_envs, 2)."""
        out = []
        for end, zone in zip((self.tail, self.head), self.zones, strict=True):
            local = points_in_frame(zone.pose, end.pose.p[:, None])[:, 0]
            inside = (local[:, 0].abs() <= ZONE_HALF[0]) & (local[:, 1].abs() <= ZONE_HALF[1])
            out.append(inside & (local[:, 2] <= ZONE_TOP))
        return torch.stack(out, -1)

    def evaluate(self):
        ends = self.ends_in_zones()
        return dict(success=ends.all(-1), tail_in_zone=ends[:, 0], head_in_zone=ends[:, 1])

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Tail then head, 3 stages each: 0 before the end is grasped (distance: the TCP to it), 1 held (the end to
        its zone's centre), 2 held inside its zone, 3 inside and let go; 6 success (0)."""
        ends = self.ends_in_zones()
        held = self.agent.grasped([self.tail, self.head])
        tail_done = ends[:, 0] & ~held[:, 0]
        nxt = tail_done.long()
        end_p = torch.stack([self.tail.pose.p, self.head.pose.p], 1)
        zone_p = torch.stack([z.pose.p for z in self.zones], 1)
        rows = torch.arange(self.num_envs, device=self.device)
        p, goal = end_p[rows, nxt], zone_p[rows, nxt]
        goal[:, 2] = SEGMENT_HALF[2]
        holding, inside = held[rows, nxt], ends[rows, nxt]
        stage = 3 * nxt + torch.where(holding, torch.where(inside, 2, 1), 0)
        distance = torch.where(
            holding, torch.linalg.norm(p - goal, dim=-1), torch.linalg.norm(self.agent.tcp.pose.p - p, dim=-1)
        )
        success = ends.all(-1)
        return torch.where(success, 6.0, stage.float()), torch.where(success, 0.0, distance)

    def near_misses(self) -> list[NearMiss]:
        """Laid straight along the zones' axis, tail at its zone's centre (True); the same 7.5 cm across (both ends
        2.5 cm outside) or 3 cm above the table; straight with the tail in its zone but bent at the middle knot so
        that the head lands 2.5 cm across outside its zone; curled back on itself, tail in, head out (False)."""

        def lay(
            shift_across: float = 0.0, middle_bend: float = 0.0, lift: float = 0.0
        ) -> Callable[[StraightenRopeEnv], None]:
            def edit(env: StraightenRopeEnv) -> None:
                zone = np_pose(env.zones[0])
                axis_yaw = yaw_of(zone.q) - math.pi / 2  # from the tail's zone to the head's
                across = np.array([-math.sin(axis_yaw), math.cos(axis_yaw)])
                bends = torch.zeros(1, NUM_SEGMENTS - 1)
                bends[0, (NUM_SEGMENTS - 1) // 2] = middle_bend
                xy = torch.tensor(zone.p[:2] + shift_across * across, dtype=torch.float32)[None]
                env._lay_rope(torch.tensor([0]), xy, torch.tensor([axis_yaw]), bends, lift)

            return edit

        # a bend at the middle knot swings the head's half (half the rope) sideways: 2.5 cm beyond the zone's
        # half width
        swing = math.asin((ZONE_HALF[0] + 0.025) / (LENGTH / 2))
        return [
            NearMiss("straight_tail_at_its_zone_centre", lay(), True),
            NearMiss("straight_but_7.5cm_across", lay(shift_across=ZONE_HALF[0] + 0.025), False),
            NearMiss("straight_but_held_3cm_above_the_table", lay(lift=0.03), False),
            NearMiss("head_swung_2.5cm_outside_its_zone", lay(middle_bend=swing), False),
            NearMiss("curled_back_head_near_the_tail", lay(middle_bend=math.pi * 0.7), False),
        ]

    def task_state(self) -> dict:
        return dict(tail=np_pose(self.tail), head=np_pose(self.head), zones=[np_pose(z) for z in self.zones])


@register_solver("ManiLong-StraightenRope-v1")
def solve_straighten_rope(env: StraightenRopeEnv, ex) -> None:
    """RLBench's six waypoints: grasp the tail where it lies, drag it to its zone, open and lift; above the head,
    grasp it, drag it to its zone, open and lift. The drags are straight TCP lines at the grasp height. The tail
    goes 2 cm beyond its zone's centre (``TAIL_OUTSET``): straightening the rope on the table pulls it back towards
    the head; the head stops 1 cm short of its zone's centre (``HEAD_INSET``)."""
    zones = [np_pose(z).p[:2] for z in env.zones]
    axis = (zones[1] - zones[0]) / np.linalg.norm(zones[1] - zones[0])  # from the tail's zone to the head's
    targets = (zones[0] - TAIL_OUTSET * axis, zones[1] - HEAD_INSET * axis)
    for end, target, name in ((env.tail, targets[0], "tail"), (env.head, targets[1], "head")):
        pose = np_pose(end)
        yaw = yaw_of(pose.q)  # the fingers close across the segment, along its y axis
        top_down_grasp(ex, [*pose.p[:2], GRASP_Z], yaw, ABOVE_Z, name)
        goal = aim_held(ex, end, [*target, SEGMENT_HALF[2]])
        goal[2] = GRASP_Z
        # checked against the table: a planned move in a demo is relative to where it leads (the zone), not to the
        # gripper, when a policy repeats it
        ex.move(top_down_grasps(goal, yaw), linear=True, label=f"drag_{name}")
        release_and_retreat(ex, [0.0, 0.0, LIFT], name)
