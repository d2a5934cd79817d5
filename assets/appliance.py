"""The link builders the box-built appliances share (``oven``, ``dishwasher``, ``sliding_cabinet``): a child link on
a joint whose frame is its parent's turned about z, a door plate with a round handle bar on standoffs, a link of
boxes (a rack, a basket), the joint friction that ManiSkill's builder drops, and the render material and density
helpers they are built with.

Boxes are ``(part, half size, centre in the link frame)``, as the assets' ``*_boxes()`` give them (and the
planning boxes are made of)."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import sapien
from mani_skill.utils.structs.articulation import Articulation

Boxes = list[tuple[str, tuple[float, float, float], tuple[float, float, float]]]


def qz(angle: float) -> list[float]:
    """The quaternion (wxyz) of a turn by ``angle`` rad about z."""
    return [math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)]


def material(color, metallic: float = 0.0) -> sapien.render.RenderMaterial:
    """An opaque render material of ``color`` (rgb), roughness 0.5."""
    return sapien.render.RenderMaterial(base_color=[*color, 1.0], metallic=metallic, roughness=0.5)


def box_density(boxes: Boxes, mass: float) -> float:
    """The density that gives ``boxes`` a total mass of ``mass``."""
    return mass / sum(8 * float(np.prod(half)) for _, half, _ in boxes)


def cavity_boxes(depth: float, width: float, height: float, floor: float, ceiling: float, wall: float) -> Boxes:
    """(part, half size, centre in the body frame: on the table under its footprint's centre, +x into it) of a
    box-built body ``depth`` x ``width`` x ``height`` open at the front (-x) from ``floor`` to ``ceiling``: the
    ``base`` block under the cavity, the ``top`` block over it, the ``left`` and ``right`` walls and the ``back``
    wall, ``wall`` thick."""
    d, w = depth / 2, width / 2
    wall_h = (ceiling - floor) / 2
    wall_z = (ceiling + floor) / 2
    top_h = (height - ceiling) / 2
    return [
        ("base", (d, w, floor / 2), (0.0, 0.0, floor / 2)),
        ("top", (d, w, top_h), (0.0, 0.0, ceiling + top_h)),
        ("left", (d, wall / 2, wall_h), (0.0, w - wall / 2, wall_z)),
        ("right", (d, wall / 2, wall_h), (0.0, -w + wall / 2, wall_z)),
        ("back", (wall / 2, w - wall, wall_h), (d - wall / 2, 0.0, wall_z)),
    ]


def jointed_link(
    builder,
    parent,
    name: str,
    kind: str,
    limits: tuple[float, float],
    anchor,
    turn: float,
    friction: float,
    damping: float,
    joint_name: str | None = None,
):
    """A child link ``name`` of ``parent`` on a ``kind`` ("revolute" or "prismatic") joint ``joint_name`` (by
    default ``<name>_joint``): the
    joint frame at ``anchor`` in the parent's frame, turned by ``turn`` rad about z (SAPIEN joints turn about, or
    slide along, their frame's x axis), the child's frame parallel to the parent's at q = 0; ``limits``,
    ``friction`` and ``damping`` as recorded for the joint (see ``restore_joint_friction``)."""
    link = builder.create_link_builder(parent)
    link.set_name(name)
    link.set_joint_name(f"{name}_joint" if joint_name is None else joint_name)
    q = qz(turn)
    link.set_joint_properties(
        kind,
        limits=[limits],
        pose_in_parent=sapien.Pose(p=anchor, q=q),
        pose_in_child=sapien.Pose(q=q),
        friction=friction,
        damping=damping,
    )
    return link


def bottom_hinged_door_boxes(
    door_size: tuple[float, float, float],
    handle_out: float,
    handle_height: float,
    handle_radius: float,
    handle_length: float,
    standoff_y: float,
) -> Boxes:
    """(part, half size, centre in the door link frame, on the hinge at the door's bottom edge) of a door plate
    ``door_size`` (thickness, width, height) with a handle bar along its width, its axis ``handle_out`` in front of
    the plate's outer face (-x) and ``handle_height`` above the hinge, on two standoffs at +-``standoff_y``: the
    plate, the standoffs and a box round the bar (``handle``)."""
    t, half_w, h = door_size[0] / 2, door_size[1] / 2, door_size[2]
    standoff = (handle_out / 2, 0.01, 0.01)
    boxes = [("plate", (t, half_w, h / 2), (0.0, 0.0, h / 2))]
    for sign in (1, -1):
        boxes.append(("standoff", standoff, (-t - handle_out / 2, sign * standoff_y, handle_height)))
    center = (-door_size[0] / 2 - handle_out, 0.0, handle_height)
    boxes.append(("handle", (handle_radius, handle_length / 2, handle_radius), center))
    return boxes


def add_handled_door(
    link,
    boxes: Boxes,
    density: float,
    bar_q,
    handle_radius: float,
    handle_length: float,
    door_color,
    handle_color,
    grip: float = 1.0,
    grip_plate: bool = True,
) -> None:
    """The collision and visual shapes of a door's ``boxes`` on ``link``, all of ``density``: the ``handle`` box
    becomes a round bar (a cylinder of ``handle_radius`` and ``handle_length`` along the local x turned by
    ``bar_q``, metallic ``handle_color``), the standoffs are ``handle_color``, the other boxes ``door_color``. The
    bar and the standoffs have a physical material of friction ``grip`` (no restitution), the other boxes too where
    ``grip_plate`` (else the default)."""
    grip_material = sapien.physx.PhysxMaterial(grip, grip, 0.0)
    for part, half, center in boxes:
        if part == "handle":
            bar = sapien.Pose(p=center, q=bar_q)
            link.add_cylinder_collision(bar, handle_radius, handle_length / 2, material=grip_material, density=density)
            link.add_cylinder_visual(bar, handle_radius, handle_length / 2, material=material(handle_color, 0.7))
            continue
        pose = sapien.Pose(p=center)
        physical = grip_material if grip_plate or part == "standoff" else None
        link.add_box_collision(pose, half, material=physical, density=density)
        link.add_box_visual(pose, half, material=material(handle_color if part == "standoff" else door_color))


def add_boxes(link, boxes: Boxes, mass: float, color, metallic: float = 0.0, visual_height: float = 1.0) -> None:
    """The collision and visual shapes of ``boxes`` on ``link`` (a rack, a basket): ``mass`` kg in all (the default
    physical material), drawn ``color`` with the boxes' heights scaled by ``visual_height``."""
    density = box_density(boxes, mass)
    for _, half, center in boxes:
        link.add_box_collision(sapien.Pose(p=center), half, density=density)
        visual = (half[0], half[1], half[2] * visual_height)
        link.add_box_visual(sapien.Pose(p=center), visual, material=material(color, metallic))


def restore_joint_friction(articulation: Articulation, friction: float | Mapping[str, float]) -> None:
    """Sets the joints' friction (one for all, or by joint name) on the built ``articulation``: ManiSkill's builder
    drops the recorded friction (damping it applies as a zero-stiffness drive)."""
    for joint in articulation.active_joints:
        joint.set_friction(friction if isinstance(friction, float | int) else friction[joint.name])
