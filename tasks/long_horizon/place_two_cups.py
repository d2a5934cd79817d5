"""ManiLong-PlaceTwoCups-v1: hang two mugs by their handles on the mug tree's spokes (RLBench's ``place_cups``,
variation 1)."""

from __future__ import annotations

import math

import sapien
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.assets.mug_tree import HANDLE_OPENING_CENTER, spoke_pose
from manilong_ms.tasks.base import NearMiss, np_pose, points_to_world
from manilong_ms.tasks.mug_tree_scene import PRE_GRASP, RIM_ANGLES, SLIDE_OFF, UNLOAD, MugTreeEnv, rim_grasp
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.sampling import sample_separated_xy, yaw_quat
from manilong_ms.tasks.skills import Move, choose_feasible, make, release_and_retreat

NUM_ON_TABLE, NUM_TO_HANG = 3, 2
FREE_SPOKES = 3  # spokes 0-2; spoke 3 carries mug 3 from the start
TREE_XY = (0.03, -0.149)  # RLBench's, relative to the task base
TREE_XY_RANGE = (0.03, 0.03)
TREE_YAW = math.radians(15)
MUG_LOW, MUG_HIGH = (-0.20, 0.08), (0.10, 0.30)
"""the mugs' region: RLBench's boundary (x -0.26..0.21, y 0.06..0.38) cut to the xArm7's reach"""
MUG_MIN_DIST = 0.11  # RLBench 0.10; two handles 6.6 cm off their axes pointing at each other need 9.9 cm
LIFT_Z = 0.25  # the mug's rim grasp is lifted to this height before the carry
OVER_TREE_Z = 0.33
"""the rim grasp's height over the spoke's tip, the mug still upright: its base 2 cm over the upper spokes' tips"""


@register_task("ManiLong-PlaceTwoCups-v1", max_episode_steps=1200)
class PlaceTwoCupsEnv(MugTreeEnv):
    """
    **Task Description:**
    RLBench's ``place_cups`` with two mugs to place (variation 1): three mugs stand on the table beside a mug
    tree whose fourth spoke already carries a mug. Hang two of them on the free spokes, each by threading its
    handle onto a spoke tilted 20 deg upward (6 physical interactions: 2 x pre-contact, grasp, post-contact).
    The handle's opening is 2.5 x 3.4 cm round a 1.32 cm spoke.

    **Randomizations:**
    - the tree: RLBench's place shifted uniformly by up to 3 cm in x and y, its yaw uniform in [-15, 15] deg
      (RLBench's +-90 deg would turn the free spokes out of the xArm7's reach);
    - mugs 0-2 upright, yaw uniform in [0, 2 pi), uniformly in x in [-0.20, 0.10], y in [0.08, 0.30] (RLBench's
      boundary cut to the reach) at least 11 cm apart (RLBench 10 cm; handles pointing at each other need 9.9);
    - mug 3 hangs at rest on spoke 3 (``assets/mug_tree.hanging_pose``).

    **Success Conditions:**
    - two of mugs 0-2 hang on spokes 0-2: a spoke's axis passes through the mug's handle opening (RLBench's
      detector is a 7 mm cylinder round each spoke, which a mug touching the spoke from outside overlaps too;
      RLBench names mugs 0 and 1, which look the same as mug 2: here any two will do), and
    - no mug is grasped.
    """

    variation_names = ("two_mugs",)
    interchangeable = ("mug[012]",)

    def _load_task(self, options: dict):
        self._load_mug_tree()

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        tree = torch.cat(
            [torch.tensor(TREE_XY) + (2 * torch.rand(b, 2) - 1) * torch.tensor(TREE_XY_RANGE), torch.zeros(b, 1)], -1
        )
        tree_q = yaw_quat((2 * torch.rand(b) - 1) * TREE_YAW)
        self.tree.set_pose(Pose.create_from_pq(tree, tree_q))
        xy = sample_separated_xy(b, NUM_ON_TABLE, MUG_LOW, MUG_HIGH, MUG_MIN_DIST)
        for k, mug in enumerate(self.mugs[:NUM_ON_TABLE]):
            mug.set_pose(
                Pose.create_from_pq(torch.cat([xy[:, k], torch.zeros(b, 1)], -1), yaw_quat(2 * math.pi * torch.rand(b)))
            )
            mug.set_linear_velocity(torch.zeros(b, 3))
            mug.set_angular_velocity(torch.zeros(b, 3))
        self._hang(self.mugs[3], 3, tree, tree_q)

    # ------------------------------------------------------------------ success
    def hung(self) -> torch.Tensor:
        """(num_envs, NUM_ON_TABLE): whether each of mugs 0-2 hangs on one of spokes 0-2."""
        return self.threaded(self.mugs[:NUM_ON_TABLE])[..., :FREE_SPOKES].any(-1)

    def evaluate(self):
        hung = self.hung()
        enough = hung.sum(-1) >= NUM_TO_HANG
        return dict(
            success=self.unless_grasped(enough, lambda: self.agent.grasped(self.mugs).any(-1)), num_hung=hung.sum(-1)
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """3 per mug hung and not held (at most 2), plus, for the next one: 0 before one of the others is grasped
        (distance: the TCP to the nearest one's rim grasp), 1 one held (its handle opening to the nearest free
        spoke's centre), 2 held with a spoke through its handle; 6 success (0), 5 at most otherwise."""
        held = self.agent.grasped(self.mugs[:NUM_ON_TABLE])
        hung = self.hung()
        n = (hung & ~held).sum(-1).clamp(max=NUM_TO_HANG)
        success = (hung.sum(-1) >= NUM_TO_HANG) & ~self.agent.grasped(self.mugs).any(-1)
        grip = torch.tensor(rim_grasp().p[None], dtype=torch.float32, device=self.device)
        opening = torch.tensor([HANDLE_OPENING_CENTER], dtype=torch.float32, device=self.device)
        grips = torch.stack([points_to_world(m.pose, grip)[:, 0] for m in self.mugs[:NUM_ON_TABLE]], 1)
        to_grip = torch.linalg.norm(self.agent.tcp.pose.p[:, None] - grips, dim=-1).masked_fill(hung, torch.inf)
        to_next = to_grip.min(-1).values.nan_to_num(posinf=0.0)
        rows = torch.arange(self.num_envs, device=self.device)
        carried = held.float().argmax(-1)
        handles = torch.stack([points_to_world(m.pose, opening)[:, 0] for m in self.mugs[:NUM_ON_TABLE]], 1)[
            rows, carried
        ]
        centers = self.spoke_frames()[0][:, :FREE_SPOKES]
        to_spoke = torch.linalg.norm(centers - handles[:, None], dim=-1).min(-1).values
        carrying = held.any(-1)
        on_spoke = carrying & hung[rows, carried]
        stage = 3 * n + torch.where(carrying, torch.where(on_spoke, 2, 1), 0)
        stages = torch.where(success, 6.0, stage.clamp(max=5).float())
        return stages, torch.where(success, 0.0, torch.where(carrying, to_spoke, to_next))

    def near_misses(self) -> list[NearMiss]:
        """Mugs 0 and 1 hung on spokes 0 and 1 (True); mugs 2 and 0 on spokes 2 and 0 (True: any two, any free
        spoke); only mug 0 hung; mug 1 hung on spoke 1 but slid 12 cm out along it, past its tip; mug 1 beside spoke
        1, 3 cm to the side, so that the spoke misses its handle (False). Each edit reads env 0's tree."""

        def hang(placed: dict[int, tuple[int, float, float]]):
            """Each mug k of ``placed`` (k: (spoke, along, aside)) of env 0 as it hangs on that spoke, moved
            ``along`` the spoke's axis and ``aside`` along its horizontal y."""

            def edit(env: PlaceTwoCupsEnv) -> None:
                tree = np_pose(env.tree)
                for k, (spoke, along, aside) in placed.items():
                    pose = tree * spoke_pose(spoke) * sapien.Pose(p=[along, aside, 0.0]) * env.hanging
                    raw = env.mugs[k].pose.raw_pose.clone()
                    raw[0] = torch.tensor([*pose.p, *pose.q], dtype=raw.dtype)
                    env.mugs[k].set_pose(Pose.create(raw))

            return edit

        return [
            NearMiss("mugs_0_and_1_on_spokes_0_and_1", hang({0: (0, 0.0, 0.0), 1: (1, 0.0, 0.0)}), True),
            NearMiss("mugs_2_and_0_on_spokes_2_and_0", hang({2: (2, 0.0, 0.0), 0: (0, 0.0, 0.0)}), True),
            NearMiss("only_mug_0_hung", hang({0: (0, 0.0, 0.0)}), False),
            NearMiss("mug_1_slid_past_the_tip_of_spoke_1", hang({0: (0, 0.0, 0.0), 1: (1, 0.12, 0.0)}), False),
            NearMiss("mug_1_3cm_beside_spoke_1", hang({0: (0, 0.0, 0.0), 1: (1, 0.0, 0.03)}), False),
        ]

    def task_state(self) -> dict:
        return dict(mugs=[np_pose(m) for m in self.mugs], spokes=self.spokes(), hanging=self.hanging)


def _hang_moves(env: PlaceTwoCupsEnv, k: int, spoke: int, in_hand: sapien.Pose, hand_q) -> list[Move]:
    """Mug ``k``, held with the TCP at ``in_hand`` in its frame, onto ``spoke``: upright (the hand turned
    ``hand_q``) over the tree, then where it would hang slid out past the spoke's tip and 1 cm up, its handle's
    opening on the spoke's axis; along the spoke; the hand backed out of its mouth. Turning on the way over, the
    screw motion swings the mug low over the table, into the mugs still standing there (checked against them: a
    brush tips one over)."""
    spoke_frame = env.spokes()[spoke]
    hung = spoke_frame * env.hanging
    out = spoke_frame.to_transformation_matrix()[:3, 0]
    start = sapien.Pose(hung.p + SLIDE_OFF * out + [0.0, 0.0, UNLOAD], hung.q) * in_hand
    end = sapien.Pose(start.p - SLIDE_OFF * out, start.q)
    back = -PRE_GRASP * end.to_transformation_matrix()[:3, 2]
    held = (env.mugs[k].name,)
    return [
        Move(f"over_spoke{spoke}", sapien.Pose([*start.p[:2], OVER_TREE_Z], hand_q), carried=held),
        Move(f"above_spoke{spoke}_tip", start, carried=held, then=end),
        Move(f"pull_mug{k}_onto_spoke{spoke}", end, collision=False, linear=True, self_motion=True, carried=held),
        Move(f"retreat_mug{k}", sapien.Pose(end.p + back, end.q), collision=False, linear=True),
    ]


@register_solver("ManiLong-PlaceTwoCups-v1")
def solve_place_two_cups(env: PlaceTwoCupsEnv, ex) -> None:
    """RLBench's waypoints per mug, mug 0 then mug 1, each onto a free spoke: above the mug, pinch its rim
    (top-down) and close; lift; ``_hang_moves`` (the slide along the spoke from another arm configuration where
    the one it arrived in meets a joint limit); open between the pull and the retreat (the mug drops onto the
    spoke). Of the free spokes (its own first) and the rim points it may pinch (``RIM_ANGLES``) it takes the first
    pair whose moves can all be planned (``choose_feasible``), and once the mug is lifted, where it really sits in
    the hand, the first free spoke (the chosen one first) it can be hung on from there."""
    free = list(range(FREE_SPOKES))
    for k in range(NUM_TO_HANG):
        mug = np_pose(env.mugs[k])
        options = [(s, angle) for s in sorted(free, key=lambda s: s != k) for angle in RIM_ANGLES]
        candidates = []
        for spoke, angle in options:
            at = mug * rim_grasp(angle)
            axis = at.to_transformation_matrix()[:3, 2]
            candidates.append(
                [
                    Move(f"above_mug{k}", sapien.Pose(at.p - PRE_GRASP * axis, at.q)),
                    Move(f"grasp_mug{k}", at, collision=False, linear=True),
                    Move(
                        f"lift_mug{k}",
                        sapien.Pose([*at.p[:2], LIFT_Z], at.q),
                        collision=False,
                        linear=True,
                        carried=(env.mugs[k].name,),
                    ),
                    *_hang_moves(env, k, spoke, rim_grasp(angle), at.q),
                ]
            )
        chosen, straight = choose_feasible(ex, candidates)
        above, at, up, *_ = candidates[chosen]
        make(ex, above, straight)
        make(ex, at, straight)
        ex.close_gripper(label=f"close_mug{k}")
        make(ex, up, straight)
        in_hand = np_pose(env.mugs[k]).inv() * np_pose(env.agent.tcp)
        spokes = sorted(free, key=lambda s: s != options[chosen][0])
        hangs = [_hang_moves(env, k, s, in_hand, np_pose(env.agent.tcp).q) for s in spokes]
        hang, straight = choose_feasible(ex, hangs)
        spoke = spokes[hang]
        free.remove(spoke)
        over, above_tip, pull, _ = hangs[hang]
        make(ex, over, straight)
        make(ex, above_tip, straight)
        make(ex, pull, straight)
        hand = np_pose(env.agent.tcp).to_transformation_matrix()[:3, 2]
        release_and_retreat(ex, -PRE_GRASP * hand, f"mug{k}")
