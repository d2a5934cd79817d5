"""The bottom-hinged front door that the oven and the dishwasher share (a door plate hinged along its bottom edge,
a round handle bar across it, swinging down towards the robot): the solver's opening of it (``open_front_door``)
and its stages of progress (``door_progress``)."""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch

from manilong_ms.tasks.skills import open_bottom_hinged_door, side_grasp_quat

DOOR_OPENED = math.radians(80)
"""The door counts as opened (stage_progress, near misses) past this angle; the solver opens it to 90 degrees."""
DOOR_PULL = math.radians(30)
"""How far the solver swings the door holding its handle; it pushes it the rest of the way from above."""
PUSH_ANGLE = math.radians(88)  # the solver pushes the door to here (the door stops at 90 degrees)
FINGERTIP = 0.0095  # the closed fingertips reach this far past the TCP
HANDLE_TILTS = tuple(math.radians(a) for a in (40, 55, 25))
"""The hand grips the handle pointing this far down from level, the first of these whose moves are all straight."""
PRE_GRASP = 0.08  # in front of the handle, along the approach (the oven and dishwasher tasks grasp their objects so)


def open_front_door(env, ex, frame: sapien.Pose, hinge_local, door_thickness: float, push_radius: float) -> None:
    """RLBench's waypoints: in front of the handle, onto it and close, swing the door down along its arc
    (``DOOR_PULL``), open and back off; then press the door's inside down from above to lying flat. RLBench grips
    the handle level; here the hand points 25-55 degrees down at it (``HANDLE_TILTS``).

    ``env``'s task state gives ``into`` (the direction into the appliance), ``hinge`` and ``hinge_axis`` (world)
    and ``handle`` (the bar's centre, world), its ``door_angle()`` how far the door is open and its
    ``door_obstacles()`` the names of the door's planning boxes (those ending in ``handle``: the box round the
    bar); ``frame``: the appliance's pose, in whose frame the hinge is at ``hinge_local``; the push is
    ``push_radius`` from the hinge on the door's inside (the door ``door_thickness`` thick)."""
    state = env.task_state()
    into, hinge, axis = state["into"], state["hinge"], state["hinge_axis"]
    # the round bar can be gripped from any side: from the front and above, the hand tilted down (about level
    # after the swing), the xArm7 swings it with straight TCP lines where a level grasp meets its wrist's
    # singularities and its own links
    up = np.array([0.0, 0.0, 1.0])
    grasps, pre = [], []
    for tilt in HANDLE_TILTS:
        approach = math.cos(tilt) * into - math.sin(tilt) * up
        closing = math.sin(tilt) * into + math.cos(tilt) * up
        for sign in (1.0, -1.0):
            grasps.append(sapien.Pose(state["handle"], side_grasp_quat(approach, sign * closing)))
            pre.append(sapien.Pose(grasps[-1].p - PRE_GRASP * approach, grasps[-1].q))
    # the push, door closed: the closed fingertips on the door's inside by its top edge, the hand pointing down
    # (held so along the arc: a hand square to the sloping door would point back at the robot's base)
    inner = frame * sapien.Pose(p=[hinge_local[0] + door_thickness / 2 + FINGERTIP, 0.0, hinge_local[2] + push_radius])
    push = sapien.Pose(inner.p, side_grasp_quat([0.0, 0.0, -1.0], frame.to_transformation_matrix()[:3, 1]))
    open_bottom_hinged_door(
        ex,
        grasps,
        pre,
        hinge,
        axis,
        DOOR_PULL,
        push,
        PUSH_ANGLE,
        "door",
        door_angle=lambda: float(env.door_angle()[0]),
        door=env.door_obstacles(),
        handle=tuple(name for name in env.door_obstacles() if name.endswith("handle")),
    )


def door_progress(
    angle: torch.Tensor, held: torch.Tensor, to_handle: torch.Tensor, handle_height: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Stages 0..3 of opening the door and the distance, (num_envs,) each, from its ``angle``, whether the handle
    is ``held`` and the TCP's distance ``to_handle``: 0 before the handle is held (``to_handle``), 1 held (the arc
    left to ``DOOR_OPENED`` at the handle's radius ``handle_height``), 2 past ``DOOR_PULL`` (held or not: the rest
    is pushed), 3 past ``DOOR_OPENED`` (0)."""
    arc = (DOOR_OPENED - angle).clamp(min=0.0) * handle_height
    opened, pulled = angle >= DOOR_OPENED, angle >= DOOR_PULL - 0.05
    stages = torch.where(opened, 3.0, torch.where(pulled, 2.0, torch.where(held, 1.0, 0.0)))
    return stages, torch.where(opened, 0.0, torch.where(pulled | held, arc, to_handle))
