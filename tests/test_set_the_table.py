"""SetTheTable's own geometry and layout (cheap: no env is built); the generic contract runs in
test_task_contract.py."""

from __future__ import annotations

import math

import numpy as np
import torch

from manilong_ms.agents.xarm7 import GRIPPER_OPEN
from manilong_ms.assets.tableware import (
    CUTLERY_PARTS,
    GLASS_RADIUS,
    HANDLE_CENTRE,
    HANDLE_HEIGHT,
    HANDLE_WIDTH,
    HOLDER_HALF,
    PLATE_HEIGHT,
    PLATE_RADIUS,
    RIM_WALL,
    item_box,
    plate_parts,
)
from manilong_ms.tasks.base import ROBOT_BASE
from manilong_ms.tasks.long_horizon.set_the_table import (
    CUTLERY_GRIP_Z,
    DETECTOR_HALF,
    DETECTORS,
    HOLDER_X,
    HOLDER_Y,
    ON_HOLDER,
    ORDER,
    PLATE_FROM_HOLDER,
    PLATE_GRIP_Z,
    SETTING_X,
    SETTING_Y,
    SetTheTableEnv,
    sample_layout,
)

PAD_REACH = 0.0095  # the xArm7's finger pads end this far past the TCP
OPEN_SPAN = 2 * GRIPPER_OPEN


def test_four_items_placed_for_the_papers_twelve_interactions():
    assert SetTheTableEnv.level == "LH-3" and SetTheTableEnv.num_interactions == 12
    assert len(ORDER) == 4 and "spoon" not in ORDER


def test_cutlery_handles_fit_the_gripper_and_its_pads():
    for name in ("fork", "knife"):
        handle = [h for h, c in CUTLERY_PARTS[name] if abs(c[0] - HANDLE_CENTRE[name]) < 1e-9]
        assert len(handle) == 1 and math.isclose(2 * handle[0][2], HANDLE_HEIGHT)
        # the fingertips stay above the surface and the pads cover most of the handle's height
        assert 0.0 < CUTLERY_GRIP_Z - PAD_REACH < 0.003
        assert HANDLE_HEIGHT - (CUTLERY_GRIP_Z - PAD_REACH) >= 0.008
    assert HANDLE_WIDTH < OPEN_SPAN
    # a few millimetres thick, as the spec's cutlery (blade 3 mm, handles 1 cm), and 17-20 cm long
    for name, parts in CUTLERY_PARTS.items():
        half, _ = item_box(name)
        assert max(2 * h[2] for h, _ in parts) <= 0.012, name
        assert 0.17 - 1e-9 <= 2 * half[0] <= 0.20 + 1e-9, name


def test_plate_and_glass_sizes():
    assert 0.20 <= 2 * PLATE_RADIUS <= 0.22 and math.isclose(PLATE_HEIGHT, 0.015)
    rim = [p for kind, _, p in plate_parts() if kind == "box"]
    assert len(rim) == 16
    assert all(math.isclose(np.linalg.norm(p.p[:2]), PLATE_RADIUS - RIM_WALL / 2, abs_tol=1e-6) for p in rim)
    # the inner fingertip clears the plate's 3 mm floor when the rim is pinched
    assert PLATE_GRIP_Z - PAD_REACH > 0.003
    assert 2 * GLASS_RADIUS < OPEN_SPAN - 0.01


def test_detectors_form_a_place_setting():
    plate, fork, knife, spoon, glass = (np.array(DETECTORS[n]) for n in ("plate", "fork", "knife", "spoon", "glass"))
    # the diner sits at +x facing the robot: their left is -y, "above" the knife is towards the robot (-x)
    assert fork[1] < plate[1] - PLATE_RADIUS < plate[1] + PLATE_RADIUS < knife[1] < spoon[1]
    assert fork[0] == plate[0] == knife[0] == spoon[0] and glass[0] < plate[0]
    assert knife[1] <= glass[1] <= spoon[1]
    # the open fingers (4 cm either side of a handle, 1 cm thick) clear the plate's rim and the spoon's bowl
    finger = OPEN_SPAN / 2 + 0.01
    assert fork[1] + finger <= -PLATE_RADIUS + 1e-9 and knife[1] - finger >= PLATE_RADIUS - 1e-9
    assert spoon[1] - knife[1] - OPEN_SPAN / 2 - 0.01 >= 0.02
    # the knife's 20 cm (blade towards -x) does not reach under the glass
    assert -item_box("knife")[0][0] - (glass[0] + GLASS_RADIUS) > 0.01
    assert all(0.04 <= DETECTOR_HALF[n] <= 0.05 for n in DETECTORS)


def test_layout_ranges_over_a_batch():
    torch.manual_seed(0)
    layout = sample_layout(500)
    setting, holder = layout["setting"], layout["holder"]
    for xy, (lo_x, hi_x), (lo_y, hi_y) in ((setting, SETTING_X, SETTING_Y), (holder, HOLDER_X, HOLDER_Y)):
        assert (xy[:, 0] >= lo_x).all() and (xy[:, 0] <= hi_x).all()
        assert (xy[:, 1] >= lo_y).all() and (xy[:, 1] <= hi_y).all()
        assert xy[:, 0].max() - xy[:, 0].min() > 0.8 * (hi_x - lo_x)  # really random
    # every place is within reach, and the open fingers over it (4 cm either side, 1 cm thick) clear the holder
    for name, (dx, dy) in DETECTORS.items():
        place = setting + torch.tensor([dx, dy])
        assert (torch.linalg.norm(place - torch.tensor(ROBOT_BASE.p[:2]), dim=-1) < 0.62).all(), name
        assert (place[:, 1] - 0.05 > holder[:, 1] + HOLDER_HALF[1]).all(), name
    plate_start = holder + torch.tensor([PLATE_FROM_HOLDER, 0.0])
    assert (plate_start[:, 0] + PLATE_RADIUS < holder[:, 0] - HOLDER_HALF[0]).all()
    # the items on the holder lie on it, 8 cm or more apart (the open fingers need 4 cm either side)
    xs = sorted(x for x, _ in ON_HOLDER.values())
    assert min(b - a for a, b in zip(xs, xs[1:], strict=False)) >= 0.08
    assert all(abs(x) + GLASS_RADIUS <= HOLDER_HALF[0] for x, _ in ON_HOLDER.values())
