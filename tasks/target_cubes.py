"""Target and distractor cubes, the scene part StackBlocks and BlockPyramid share: target cubes in the variation's
colour and distractors in one other colour (``TargetCubesEnv``)."""

from __future__ import annotations

import torch

from manilong_ms.agents.planner import Box
from manilong_ms.assets.colors import COLOR_NAMES, COLORS, PALETTE
from manilong_ms.assets.primitives import build_cube, set_color
from manilong_ms.tasks.base import ManiLongEnv, np_pose


class TargetCubesEnv(ManiLongEnv):
    """``num_targets`` cubes ``target_cube_<i>`` and ``num_distractors`` cubes ``distractor_cube_<i>`` (edge
    ``2 cube_half``, ``cube_mass``): variation v colours the targets with RLBench colour v and the distractors
    with one other random colour; any target cube serves where another does."""

    variation_names = COLOR_NAMES
    symmetries = {"*_cube_*": 4}
    interchangeable = ("target_cube_*",)
    num_targets: int
    num_distractors: int
    cube_half: float
    cube_mass: float

    def _load_cubes(self) -> None:
        def cubes(kind: str, n: int) -> list:
            return [build_cube(self.scene, f"{kind}_cube_{i}", self.cube_half, self.cube_mass) for i in range(n)]

        self.targets = cubes("target", self.num_targets)
        self.distractors = cubes("distractor", self.num_distractors)

    @property
    def cubes(self):
        return self.targets + self.distractors

    def _color_cubes(self, env_idx: torch.Tensor) -> None:
        target = self.variation[env_idx]
        other = (target + torch.randint(1, len(COLORS), (len(env_idx),))) % len(COLORS)
        for cube in self.targets:
            set_color(cube, env_idx, PALETTE[target])
        for cube in self.distractors:
            set_color(cube, env_idx, PALETTE[other])

    def cube_boxes(self, env_index: int = 0) -> list[Box]:
        """Every cube's planning box."""
        return [Box(c.name, (self.cube_half,) * 3, np_pose(c, env_index)) for c in self.cubes]
