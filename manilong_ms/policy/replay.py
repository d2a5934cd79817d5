"""The ``replay`` baseline: the demo's decision-frame actions replayed open loop, in order (a floor)."""

from __future__ import annotations

from manilong_ms.demos import Demo
from manilong_ms.observation import Observation, Segmentation
from manilong_ms.policy.base import Action, Policy, demo_table, register_policy


@register_policy
class ReplayPolicy(Policy):
    name = "replay"

    def reset(self, demo: Demo) -> None:
        self.demo = demo_table(demo)
        self.decision = 0

    def act(self, obs: Observation, segmentation: Segmentation | None = None) -> Action | None:
        k = self.decision
        if k >= len(self.demo) - 1:
            return None
        self.decision += 1
        return Action(
            pose=self.demo["action"][k].double().numpy(),
            gripper_open=bool(self.demo["action_gripper_open"][k] > 0.5),
            collision=bool(self.demo["collision"][k]),
            demo_step=k,
            gripper_command=float(self.demo["action_gripper_command"][k]),
        )
