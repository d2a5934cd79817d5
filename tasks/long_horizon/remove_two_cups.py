"""ManiLong-RemoveTwoCups-v1: take two mugs off the mug tree and put each on its spot on the table (RLBench's
``remove_cups``, variation 1)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch
from mani_skill.utils.structs.pose import Pose

from manilong_ms.assets.mug_tree import MUG_RADIUS, mug_sample_points
from manilong_ms.tasks.base import NearMiss, np_pose, points_in_frame, points_to_world
from manilong_ms.tasks.mug_tree_scene import PRE_GRASP, SLIDE_OFF, UNLOAD, MugTreeEnv, rim_grasp
from manilong_ms.tasks.registry import register_solver, register_task
from manilong_ms.tasks.skills import approach_and_grasp, carry, pull_along, release_and_retreat

NUM_REMOVED = 2
TREE_XY = (0.03, -0.151)  # RLBench's, relative to the task base
TREE_XY_RANGE = (0.03, 0.03)  # half widths of the uniform shift of the whole layout
SPOTS = ((0.085, 0.269), (0.008, 0.208))  # RLBench's table detectors 0 and 1 (the base frame)
SPOT_HALF = (0.025, 0.025, 0.005)  # RLBench's: 5 x 5 x 1 cm boxes at table level
SPOT_COLOR = (0.9, 0.9, 0.9)
PLACE_DROP = 0.01  # a mug is released with its base this far over the table
ABOVE_SPOT = 0.12  # the mug's base this high over its spot before it is lowered


def build_spot_marker(scene, name: str):
    """A table spot as RLBench has it, a detector without collision; drawn as a 1 mm plate on the table (the
    point clouds leave out anything lower than 5 mm, as they leave out the table)."""
    builder = scene.create_actor_builder()
    material = sapien.render.RenderMaterial(base_color=[*SPOT_COLOR, 1.0])
    builder.add_box_visual(sapien.Pose(p=[0.0, 0.0, 0.0005]), [SPOT_HALF[0], SPOT_HALF[1], 0.0005], material=material)
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)


@register_task("ManiLong-RemoveTwoCups-v1", max_episode_steps=1200)
class RemoveTwoCupsEnv(MugTreeEnv):
    """
    **Task Description:**
    RLBench's ``remove_cups`` with two mugs to remove (variation 1): four mugs hang by their handles from the four
    spokes of a mug tree (a spoke really threads each handle's 2.5 x 3.4 cm opening). Take mugs 0 and 1 off
    their spokes and put each on its spot on the table (6 physical interactions: 2 x pre-contact, grasp,
    post-contact). A mug hangs as it comes to rest on its spoke (``assets/mug_tree.hanging_pose``, settled once
    in simulation): its axis 67 deg from vertical, handle up; RLBench's 1.25 kg mesh hangs at about 54 deg.

    **Randomizations:**
    - the whole layout (tree and spots, RLBench's relative positions) shifted uniformly by up to 3 cm in x and y;
      RLBench fixes the base's yaw, and so does this task.

    **Success Conditions:**
    - mug i (i = 0, 1) overlaps table spot i, a 5 x 5 x 1 cm box at table level (RLBench's detectors), tested
      with points on the mug's base, wall and handle, and
    - no mug is grasped.
    """

    variation_names = ("two_mugs",)
    hidden_at_reset = ("spot0", "spot1")  # 1 mm plates: the point clouds leave out what is under 5 mm

    def _load_task(self, options: dict):
        self._load_mug_tree()
        self.spots = [build_spot_marker(self.scene, f"spot{k}") for k in range(NUM_REMOVED)]
        self.mug_points = torch.tensor(mug_sample_points(), dtype=torch.float32, device=self.device)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        shift = (2 * torch.rand(b, 2) - 1) * torch.tensor(TREE_XY_RANGE)
        z = torch.zeros(b, 1)
        upright = torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(b, -1)
        tree = torch.tensor(TREE_XY) + shift
        self.tree.set_pose(Pose.create_from_pq(torch.cat([tree, z], -1), upright))
        for k, spot in enumerate(self.spots):
            spot.set_pose(Pose.create_from_pq(torch.cat([torch.tensor(SPOTS[k]) + shift, z], -1), upright))
        for k, mug in enumerate(self.mugs):
            self._hang(mug, k, torch.cat([tree, z], -1), upright)

    # ------------------------------------------------------------------ success
    def mugs_on_spots(self) -> torch.Tensor:
        """(num_envs, NUM_REMOVED): whether mug i overlaps spot i."""
        half = torch.tensor(SPOT_HALF, device=self.device)
        on = []
        for mug, spot in zip(self.mugs[:NUM_REMOVED], self.spots, strict=True):
            local = points_in_frame(spot.pose, points_to_world(mug.pose, self.mug_points))
            local[..., 2] -= SPOT_HALF[2]
            on.append((local.abs() <= half).all(-1).any(-1))
        return torch.stack(on, -1)

    def evaluate(self):
        on = self.mugs_on_spots()
        both = on.all(-1)
        return dict(
            success=self.unless_grasped(both, lambda: self.agent.grasped(self.mugs).any(-1)), num_removed=on.sum(-1)
        )

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """3 per mug on its spot and not held, plus, for the next one (mug 0, then mug 1): 0 before it is grasped
        (distance: the TCP to its rim grasp), 1 held (its base to its spot), 2 held less than 3 cm over its spot;
        6 success (0), 5 at most otherwise."""
        held = self.agent.grasped(self.mugs[:NUM_REMOVED])
        on = self.mugs_on_spots()
        placed = on & ~held
        success = on.all(-1) & ~self.agent.grasped(self.mugs).any(-1)
        n = placed.sum(-1)
        nxt = (~placed).to(torch.uint8).argmax(-1)  # the first mug not yet placed
        rows = torch.arange(self.num_envs, device=self.device)
        base = torch.stack([m.pose.p for m in self.mugs[:NUM_REMOVED]], 1)[rows, nxt]
        spot = torch.stack([s.pose.p for s in self.spots], 1)[rows, nxt]
        grip = torch.tensor(rim_grasp().p[None], dtype=torch.float32, device=self.device)
        grasp_p = torch.stack([points_to_world(m.pose, grip)[:, 0] for m in self.mugs[:NUM_REMOVED]], 1)[rows, nxt]
        carrying = held[rows, nxt]
        to_spot = torch.linalg.norm(base - spot, dim=-1)
        close = carrying & (to_spot < 0.03)
        stage = 3 * n + torch.where(carrying, torch.where(close, 2, 1), 0)
        distance = torch.where(carrying, to_spot, torch.linalg.norm(self.agent.tcp.pose.p - grasp_p, dim=-1))
        return torch.where(success, 6.0, stage.clamp(max=5).float()), torch.where(success, 0.0, distance)

    def near_misses(self) -> list[NearMiss]:
        """Mugs 0 and 1 upright on their spots (True); only mug 0 on its spot; mugs 0 and 1 on each other's spots;
        mug 1 upright 2 cm beyond its spot's edge; mug 1 held 3 cm over its spot (False)."""

        def put(placed: dict[int, tuple[int, float, float]]):
            """Each mug k of ``placed`` (k: (spot, dx, z)) of env 0 upright on that spot, ``dx`` off its centre in x,
            its base ``z`` over the table."""

            def edit(env: RemoveTwoCupsEnv) -> None:
                for k, (spot, dx, z) in placed.items():
                    x, y, _ = env.spots[spot].pose.p[0].tolist()
                    raw = env.mugs[k].pose.raw_pose.clone()
                    raw[0] = torch.tensor([x + dx, y, z, 1.0, 0.0, 0.0, 0.0])
                    env.mugs[k].set_pose(Pose.create(raw))

            return edit

        beyond = SPOT_HALF[0] + MUG_RADIUS + 0.02
        return [
            NearMiss("mugs_0_and_1_on_their_spots", put({0: (0, 0.0, 0.0), 1: (1, 0.0, 0.0)}), True),
            NearMiss("only_mug_0_on_its_spot", put({0: (0, 0.0, 0.0)}), False),
            NearMiss("mugs_0_and_1_on_each_others_spots", put({0: (1, 0.0, 0.0), 1: (0, 0.0, 0.0)}), False),
            NearMiss("mug_1_2cm_beyond_its_spot", put({0: (0, 0.0, 0.0), 1: (1, beyond, 0.0)}), False),
            NearMiss("mug_1_3cm_over_its_spot", put({0: (0, 0.0, 0.0), 1: (1, 0.0, 0.03)}), False),
        ]

    # ---------------------------------------------------------------- planning
    def task_state(self) -> dict:
        return dict(
            mugs=[np_pose(m) for m in self.mugs],
            spots=[np_pose(s) for s in self.spots],
            spokes=self.spokes(),
        )


@register_solver("ManiLong-RemoveTwoCups-v1")
def solve_remove_two_cups(env: RemoveTwoCupsEnv, ex) -> None:
    """RLBench's six waypoints per mug, mug 0 then mug 1: to the pre-grasp along the mug's axis, onto its rim
    (opposite the handle) and close; raise it off the spoke and slide it out along the spoke past its tip; carry
    it upright over its spot (the hand top-down), lower it, open and retreat upwards."""
    grasp = rim_grasp()
    for k in range(NUM_REMOVED):
        state = env.task_state()
        mug, spoke, spot = state["mugs"][k], state["spokes"][k], state["spots"][k]
        at = mug * grasp
        axis = at.to_transformation_matrix()[:3, 2]
        approach_and_grasp(ex, at, sapien.Pose(at.p - PRE_GRASP * axis, at.q), f"mug{k}")
        pull_along(ex, [0.0, 0.0, 1.0], UNLOAD, f"mug{k}_off_spoke{k}")
        pull_along(ex, spoke.to_transformation_matrix()[:3, 0], SLIDE_OFF, f"mug{k}_along_spoke{k}")
        goals = []
        for turn in np.arange(8) * math.pi / 4:
            place = sapien.Pose(p=[*spot.p[:2], PLACE_DROP], q=[math.cos(turn / 2), 0.0, 0.0, math.sin(turn / 2)])
            goals.append(place * grasp)
        above = [sapien.Pose(g.p + [0.0, 0.0, ABOVE_SPOT], g.q) for g in goals]
        carry(ex, env.mugs[k], above, f"spot{k}")
        tcp = np_pose(env.agent.tcp)
        ex.move(sapien.Pose(tcp.p - [0.0, 0.0, ABOVE_SPOT], tcp.q), linear=True, collision=False, label=f"lower_mug{k}")
        release_and_retreat(ex, [0.0, 0.0, ABOVE_SPOT], f"mug{k}")
