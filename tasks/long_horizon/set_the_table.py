"""ManiLong-SetTheTable-v1: set a place with the plate, fork, knife and glass, the spoon already laid (RLBench
``set_the_table``)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import sapien
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.assets.primitives import outline_bars
from manilong_ms.assets.tableware import (
    GLASS_HEIGHT,
    GLASS_RADIUS,
    HANDLE_CENTRE,
    HOLDER_HALF,
    HOLDER_TOP,
    RIM_MID,
    build_cutlery,
    build_glass,
    build_holder,
    build_place_mat,
    build_plate,
    item_box,
    item_half_height,
)
from manilong_ms.tasks.base import ManiLongEnv, NearMiss, np_pose
from manilong_ms.tasks.edits import hold_in_gripper, put_at_rest
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import top_down_grasps, top_down_quat, yaw_of, yaw_quat
from manilong_ms.tasks.skills import Move, choose_feasible, make, release_and_retreat

ITEMS = ("glass", "plate", "fork", "knife", "spoon")
ORDER = ("glass", "plate", "fork", "knife")  # the four the robot places, in the solver's order
# detectors (setting frame: the plate's detector at the origin, yaw 0; the diner sits at +x, facing the robot)
DETECTORS = dict(
    plate=(0.0, 0.0),
    fork=(0.0, -0.165),  # the diner's left: the robot's right
    knife=(0.0, 0.155),
    spoon=(0.0, 0.235),
    glass=(-0.15, 0.17),  # "just above" knife and spoon, from the diner: towards the robot
)
DETECTOR_HALF = dict(plate=0.05, fork=0.04, knife=0.04, spoon=0.04, glass=0.04)  # xy half sizes
MARKED = ("glass", "fork", "knife", "spoon")
"""the outlines whose sides along x stand as bars (``outline_bars``): the plate covers its own outline"""
DETECTOR_TOP = 0.08  # an item's centre must be below this (and above the table)
ALIGN = math.radians(30)  # cutlery within this of the setting's x axis (either way round)
UPRIGHT_COS = math.cos(math.radians(30))  # the glass's axis within 30 degrees of vertical
SETTING_X, SETTING_Y = (-0.05, 0.01), (0.06, 0.10)
HOLDER_X, HOLDER_Y = (-0.08, -0.02), (-0.30, -0.26)
PLATE_FROM_HOLDER = -0.25  # the plate lies on the table this far from the holder's centre along x
# holder frame: (x, y) of the items standing or lying on it; the cutlery lies along the holder's y
ON_HOLDER = dict(glass=(-0.085, 0.0), knife=(0.005, 0.0), fork=(0.085, 0.0))
CUTLERY_GRIP_Z = 0.011  # TCP above the underside: the fingertips 1.5 mm off the surface
PLATE_GRIP_Z = 0.0135  # ... the inner fingertip 4 mm up, clear of the 3 mm floor
GLASS_GRIP_Z = 0.07
PRE_GRASP = 0.10
TRANSIT_Z = 0.17
DROP = 0.003  # items are let go this far above the table
RETREAT = 0.08
OVER_XY = 0.03  # stage 2: the held item's centre this close to its detector's horizontally


def grip_point(name: str) -> tuple[float, float, float]:
    """Where the TCP grips an item, in its frame: the glass high on its side, the plate's rim on its -y side
    (as it lies at reset), the cutlery's handle."""
    if name == "glass":
        return 0.0, 0.0, GLASS_GRIP_Z
    if name == "plate":
        return 0.0, -RIM_MID, PLATE_GRIP_Z
    return HANDLE_CENTRE[name], 0.0, CUTLERY_GRIP_Z


def sample_layout(b: int) -> dict[str, torch.Tensor]:
    """``b`` layouts: the setting's origin (the plate detector's centre) and the holder's centre on the table,
    (b, 2) each."""

    def uniform(lo_hi):
        return lo_hi[0] + (lo_hi[1] - lo_hi[0]) * torch.rand(b)

    return dict(
        setting=torch.stack([uniform(SETTING_X), uniform(SETTING_Y)], -1),
        holder=torch.stack([uniform(HOLDER_X), uniform(HOLDER_Y)], -1),
    )


@register_task("ManiLong-SetTheTable-v1", max_episode_steps=2500)
class SetTheTableEnv(ManiLongEnv):
    """
    **Task Description:**
    A glass stands and a knife and a fork lie on a wooden holder board; a plate lies on the table beside it; the
    spoon is already laid. Set the place: the plate in the centre of the place mat, the fork to its left, the knife
    to its right (inside the spoon), the glass just above them (12 physical interactions: 4 x pre-contact, grasp,
    post-contact; glass, plate, fork, knife in that order).

    RLBench's task places five items (15 interactions), but the paper counts it as LH-3 with 12, the count the
    registry requires of an LH-3 task. The spoon starts laid in its place (the variant that needs exactly 4
    pick-and-places and keeps RLBench's success condition, which also asks the spoon to be in its detector): of
    the three cutlery items it is the one with no thick handle (a 6 mm handle, an 8 mm bowl), the hardest
    for a parallel gripper to pinch lying flat, and the spoon's place is the outermost, farthest from the robot.

    RLBench's model is missing; its items are estimated (the spec's sizes): a 21 cm plate, 1.5 cm high, a floor
    disc with a rim ring of 16 boxes (5 mm wall, 0.14 kg: melamine; a 0.3 kg china plate held by its rim alone tips
    out of the fingers in PhysX); a fork (18 x 2.5 cm), a knife (20 x 2 cm) and a spoon
    (17 x 4 cm) of thin boxes with 1.8 cm wide, 1 cm thick handles (blade 3 mm, tines 4 mm, 45-70 g); a glass,
    a solid cylinder of 6.5 cm x 10 cm, 0.2 kg (7 cm in the spec: the xArm7's fingers open to 8 cm). Friction 1.
    The grasps are physical and top-down: the cutlery by its handle, the TCP 1.1 cm above its underside (the
    finger pads end 9.5 mm past the TCP, so they pinch the lowest 8.5 mm of the handle with the fingertips 1.5
    mm off the surface); the plate by its rim on its -y side (the robot's right), the fingers either side of
    the rim wall; the glass across its diameter 7 cm up. RLBench's holder is not known ("a static holder where the
    items start"): here it is a 25 x 20 x 1 cm kinematic board on which the glass stands and the cutlery lies
    flat, 8-9 cm apart (the open fingers need 4 cm on each side); the plate (21 cm across) does not fit on it
    and lies on the table 25 cm nearer the robot. Items standing in slots would need the cutlery turned from
    upright to flat on the way, which a top-down parallel grasp cannot do. The place mat draws the five
    detectors' outlines on the table (visual only, no collision): RLBench's detectors are invisible, but here
    the setting moves and a policy must see where it is. The outlines are flat, below the 5 mm over the table that
    the point cloud leaves out, so the two sides along x of the glass's and the cutlery's outlines also stand as
    8 mm bars (``MARKED``; the plate covers its own outline). Without them the nearest object the point cloud
    showed beside the plate's place was one still on the holder, which is laid out apart from the setting.

    **Randomizations:**
    - one variation (RLBench's only one);
    - base yaw 0 (RLBench's is fixed); the setting's origin (the plate detector's centre) is uniform in x in
      [-0.05, 0.01], y in [0.06, 0.10]; the detectors lie at fixed offsets from it: fork (0, -16.5 cm), knife
      (0, +15.5 cm), spoon (0, +23.5 cm), glass (-15 cm, +17 cm), the diner sitting across the table from the
      robot (at +x), so "left" is the robot's right and "above" is towards the robot;
    - the holder's centre is uniform in x in [-0.08, -0.02], y in [-0.30, -0.26]; on it the glass stands at
      holder x -8.5 cm, the knife and the fork lie along y at x +0.5 and +8.5 cm, handles towards +y; the plate
      lies 25 cm towards the robot from the holder's centre. RLBench randomises the base's position over its
      workspace; these ranges keep every grasp and place within the xArm7's reach (base at (-0.45, 0, 0)).

    **Success Conditions:**
    - each of the five items' centre lies in its detector, a box of 8 cm (plate: 10 cm) in x and y about its
      place and from the table to 8 cm up (RLBench's proximity sensors, sizes unknown);
    - the fork, knife and spoon lie within 30 degrees of the setting's x axis, either way round (RLBench's
      detectors, boxes about the size of each item, hold a fork only lying along its box), and the glass stands
      within 30 degrees of upright (not in RLBench: a glass on its side is no glass set);
    - nothing is grasped.
    """

    level = "LH-3"
    num_interactions = 12
    variation_names = ("set_the_table",)
    symmetries = {"plate": 16, "glass": 0}

    def _load_task(self, options: dict):
        self.holder = build_holder(self.scene)
        outlines = [(DETECTORS[n], (DETECTOR_HALF[n], DETECTOR_HALF[n])) for n in ITEMS]
        bars = [bar for n in MARKED for bar in outline_bars((DETECTOR_HALF[n],) * 2, DETECTORS[n], sides="y")]
        self.place_mat = build_place_mat(self.scene, outlines, bars)
        self.items = dict(
            glass=build_glass(self.scene),
            plate=build_plate(self.scene),
            **{n: build_cutlery(self.scene, n) for n in ("fork", "knife", "spoon")},
        )

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        layout = sample_layout(b)
        zeros, identity = torch.zeros(b, 1), yaw_quat(torch.zeros(b))
        setting, holder = layout["setting"], layout["holder"]
        self.place_mat.set_pose(Pose.create_from_pq(torch.cat([setting, zeros], -1), identity))
        self.holder.set_pose(Pose.create_from_pq(torch.cat([holder, zeros + HOLDER_HALF[2]], -1), identity))
        along_y = yaw_quat(torch.full((b,), math.pi / 2))
        poses = dict(
            plate=(torch.cat([holder + torch.tensor([PLATE_FROM_HOLDER, 0.0]), zeros], -1), identity),
            spoon=(torch.cat([setting + torch.tensor(DETECTORS["spoon"]), zeros], -1), identity),
        )
        for name, xy in ON_HOLDER.items():
            poses[name] = (torch.cat([holder + torch.tensor(xy), zeros + HOLDER_TOP], -1), along_y)
        for name, (p, q) in poses.items():
            item = self.items[name]
            item.set_pose(Pose.create_from_pq(p, q))
            item.set_linear_velocity(torch.zeros(b, 3))
            item.set_angular_velocity(torch.zeros(b, 3))

    # ---------------------------------------------------------------------------------------------- success
    def targets(self) -> torch.Tensor:
        """The detectors' centres on the table (z 0), (num_envs, 5, 3), in ``ITEMS`` order."""
        local = torch.tensor([[*DETECTORS[n], 0.0] for n in ITEMS], device=self.device)
        return self.place_mat.pose.p[:, None] + local

    def item_centres(self) -> torch.Tensor:
        """The items' bounding-box centres in the world, (num_envs, 5, 3), in ``ITEMS`` order."""
        centres = []
        for name in ITEMS:
            pose = self.items[name].pose
            up = torch.tensor([0.0, 0.0, item_half_height(name)], device=self.device).expand(self.num_envs, 3)
            centres.append(pose.p + quaternion_apply(pose.q, up))
        return torch.stack(centres, 1)

    def items_set(self) -> torch.Tensor:
        """Whether each item is in its detector and, for the cutlery and the glass, turned right, (num_envs, 5)."""
        offset = self.item_centres() - self.targets()
        half = torch.tensor([DETECTOR_HALF[n] for n in ITEMS], device=self.device)
        inside = (offset[..., :2].abs() <= half[:, None]).all(-1)
        inside &= (offset[..., 2] >= 0.0) & (offset[..., 2] <= DETECTOR_TOP)
        for k, name in enumerate(ITEMS):
            pose = self.items[name].pose
            if name == "glass":
                axis = quaternion_apply(pose.q, torch.tensor([0.0, 0.0, 1.0], device=self.device).expand_as(pose.p))
                inside[:, k] &= axis[:, 2] >= UPRIGHT_COS
            elif name != "plate":
                axis = quaternion_apply(pose.q, torch.tensor([1.0, 0.0, 0.0], device=self.device).expand_as(pose.p))
                inside[:, k] &= axis[:, 0].abs() >= math.cos(ALIGN) * torch.linalg.norm(axis, dim=-1)
        return inside

    def _grasped(self) -> torch.Tensor:
        return self.agent.grasped([self.items[n] for n in ITEMS])

    def evaluate(self):
        done = self.items_set()
        return dict(success=self.unless_grasped(done.all(-1), lambda: self._grasped().any(-1)), items_set=done.sum(-1))

    # ------------------------------------------------------------------------------------------ dense reward
    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """3 per item of ``ORDER`` set and not held, plus, for the first not set: 0 before any of them is grasped
        (distance: the TCP to its centre), 1 one held (its centre to its detector's), 2 held within 3 cm of it
        horizontally; 12 success (0), 11 at most otherwise."""
        grasped = self._grasped()
        rank = [ITEMS.index(n) for n in ORDER]
        placed = self.items_set()[:, rank] & ~grasped[:, rank]
        success = self.items_set().all(-1) & ~grasped.any(-1)
        centres, targets = self.item_centres(), self.targets()
        nxt = torch.tensor(rank, device=self.device)[(~placed).float().argmax(-1)]
        held = grasped[:, rank].any(-1)
        held_k = torch.tensor(rank, device=self.device)[grasped[:, rank].float().argmax(-1)]
        carried = centres.gather(1, held_k[:, None, None].expand(-1, 1, 3))[:, 0]
        goal = targets.gather(1, held_k[:, None, None].expand(-1, 1, 3))[:, 0]
        to_goal = torch.linalg.norm(carried - goal, dim=-1)
        over = torch.linalg.norm(carried[:, :2] - goal[:, :2], dim=-1) < OVER_XY
        next_centre = centres.gather(1, nxt[:, None, None].expand(-1, 1, 3))[:, 0]
        reach = torch.linalg.norm(self.agent.tcp.pose.p - next_centre, dim=-1)
        stage = 3 * placed.sum(-1) + torch.where(held, torch.where(over, 2, 1), 0)
        stages = torch.where(success, 12.0, stage.clamp(max=11).float())
        return stages, torch.where(success, 0.0, torch.where(held, to_goal, reach))

    # ------------------------------------------------------------------------------------------- near misses
    def _hold_glass_set(self) -> None:
        """Everything set, the glass still held where the solver lets it go (``hold_in_gripper``)."""
        set_items()(self)
        glass = np_pose(self.items["glass"])
        grip = (glass * sapien.Pose(p=list(grip_point("glass")))).p
        hold_in_gripper(
            self,
            top_down_grasps(grip, 0.0) + top_down_grasps(grip, math.pi / 2),
            lambda: set_items(only=("glass",), step=False)(self),
            lambda box: box.name == "glass",
            "the grasp of the glass set in its place",
        )

    def near_misses(self) -> list[NearMiss]:
        """Everything set, exactly or each item 1.5 cm off and turned 10 degrees (True); the knife 3 cm outside its
        detector, the fork and knife swapped, the glass lying on its side in its place, the glass set but still
        held (False)."""
        out = DETECTOR_HALF["knife"] + 0.03
        on_side = sapien.Pose(
            p=[0.0, GLASS_HEIGHT / 2, GLASS_RADIUS], q=[math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0]
        )
        return [
            NearMiss("all set", set_items(), True),
            NearMiss("all set, 1.5 cm off and turned 10 degrees", set_items(shift=0.015, turn=math.radians(10)), True),
            NearMiss("knife 3 cm outside its detector", set_items(moved={"knife": (-out, 0.0)}), False),
            NearMiss(
                "fork and knife swapped",
                set_items(places={"fork": DETECTORS["knife"], "knife": DETECTORS["fork"]}),
                False,
            ),
            NearMiss("glass lying on its side in its place", set_items(glass_pose=on_side), False),
            NearMiss("all set, the glass still held", lambda e: e._hold_glass_set(), False),
        ]

    # ---------------------------------------------------------------------------------------------- planning
    def item_boxes(self, env_index: int = 0) -> list[Box]:
        boxes = []
        for name, item in self.items.items():
            half, centre = item_box(name)
            boxes.append(Box(name, half, np_pose(item, env_index) * sapien.Pose(p=list(centre))))
        return boxes

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        holder = Box("holder", HOLDER_HALF, np_pose(self.holder, env_index))
        return super().planning_obstacles(env_index) + [holder] + self.item_boxes(env_index)

    def task_state(self) -> dict:
        """The items' poses (by name), their targets (the pose each item's origin is set at), the order they
        are placed in, for env 0."""
        targets = self.targets()[0].cpu().numpy()
        return dict(
            items={n: np_pose(item) for n, item in self.items.items()},
            targets={n: sapien.Pose(targets[k]) for k, n in enumerate(ITEMS)},
            order=list(ORDER),
        )


def set_items(
    shift: float = 0.0,
    turn: float = 0.0,
    moved: dict[str, tuple[float, float]] | None = None,
    places: dict[str, tuple[float, float]] | None = None,
    glass_pose: sapien.Pose | None = None,
    only: tuple[str, ...] = ITEMS,
    step: bool = True,
):
    """An edit laying env 0's items (``only``) at rest in their places on the place mat (``places`` instead for
    those it names), the k-th shifted by (-1)^k ``shift`` along x and turned by (-1)^k ``turn``, those in ``moved``
    further by their (dx, dy); the glass at ``glass_pose`` in its place instead of upright; then (``step``) one
    physics step."""

    def edit(env: SetTheTableEnv) -> None:
        for k, name in enumerate(only):
            x, y = (places or {}).get(name, DETECTORS[name])
            dx, dy = (moved or {}).get(name, (0.0, 0.0))
            sign = (-1) ** k
            a = sign * turn
            p = (x + dx + sign * shift, y + dy, 0.0)
            q = (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2))
            if name == "glass" and glass_pose is not None:
                p, q = tuple(np.add(p, glass_pose.p)), tuple(glass_pose.q)
            put_at_rest(env.items[name], env.place_mat, p, q)
        # one physics step, so that the grasp query (the last step's contacts, on the CPU) reads this scene and not
        # the one before the reset (a probe holding the glass leaves the fingers' contacts with it until a step)
        if step:
            env.scene.step()

    return edit


def _item_moves(env: SetTheTableEnv, name: str) -> list[list[Move]]:
    """The moves that pick ``name`` and put it over its place, one sequence per flip of its top-down grasp: above
    it, onto the grip point (the fingers then close), lift, carry over the place (the cutlery turned onto the
    setting's x axis), lower it to ``DROP`` above the table. The place assumes the item sits in the hand as the
    grasp means it to; ``_lower_pose`` corrects it."""
    state = env.task_state()
    pose, target = state["items"][name], state["targets"][name]
    grip = pose * sapien.Pose(p=list(grip_point(name)))
    closing = grip.to_transformation_matrix()[:3, 1]  # across the handle / radial to the rim / any for the glass
    yaw = math.atan2(-closing[0], closing[1]) if name != "glass" else 0.0
    item_goal_yaw = 0.0 if name in ("fork", "knife") else yaw_of(pose.q)
    candidates = []
    for g in top_down_grasps(grip.p, yaw):
        in_hand = g.inv() * pose
        goal = sapien.Pose([*target.p[:2], DROP], [math.cos(item_goal_yaw / 2), 0.0, 0.0, math.sin(item_goal_yaw / 2)])
        place = goal * in_hand.inv()
        place = sapien.Pose(place.p, top_down_quat(yaw_of(g.q) + (item_goal_yaw - yaw_of(pose.q))))
        candidates.append(
            [
                Move(f"above_{name}", sapien.Pose(g.p + [0.0, 0.0, PRE_GRASP], g.q)),
                Move(f"grasp_{name}", g, collision=False, linear=True),
                Move(f"lift_{name}", sapien.Pose([*g.p[:2], TRANSIT_Z], g.q), collision=False, linear=True),
                Move(f"over_{name}", sapien.Pose([*place.p[:2], TRANSIT_Z], place.q), ignore=(name,)),
                Move(f"lower_{name}", place, collision=False, linear=True),
            ]
        )
    return candidates


def _lower_pose(env: SetTheTableEnv, name: str, planned: sapien.Pose) -> sapien.Pose:
    """The TCP pose, ``planned``'s orientation, that brings the held item's origin over its place with its lowest
    point ``DROP`` above the table: corrects for where the item really sits in the hand, and for how it hangs
    in it (the plate, held by its rim, tips a few degrees)."""
    tcp = sapien.Pose(q=planned.q)
    in_hand = np_pose(env.agent.tcp).inv() * np_pose(env.items[name])
    held = tcp * in_hand  # the item as it would hang with the TCP at the origin
    half, centre = item_box(name)
    corners = [held * sapien.Pose(p=np.add(centre, np.multiply(half, s))) for s in itertools.product((-1, 1), repeat=3)]
    lowest = min(c.p[2] for c in corners)
    target = env.task_state()["targets"][name]
    return sapien.Pose([*(target.p[:2] - held.p[:2]), DROP - lowest], planned.q)


@register_solver("ManiLong-SetTheTable-v1")
def solve_set_the_table(env: SetTheTableEnv, ex) -> None:
    """For the glass, the plate, the fork and the knife in turn: above the item, straight down onto its grip
    point and close, lift, carry over its place (the cutlery turned from along the holder to along the setting),
    straight down until the item is ``DROP`` above the table (correcting for how it sits in the hand), open and
    retreat straight up; the grasp flip is the first whose moves can be straight lines (``choose_feasible``)."""
    for name in ORDER:
        candidates = _item_moves(env, name)
        k, straight_lines = choose_feasible(ex, candidates)
        for move in candidates[k]:
            if move.label == f"lower_{name}":
                move = move._replace(pose=_lower_pose(env, name, move.pose))
            make(ex, move, straight_lines)
            if move.label == f"grasp_{name}":
                ex.close_gripper(label=f"close_{name}")
        release_and_retreat(ex, [0.0, 0.0, RETREAT], name)
