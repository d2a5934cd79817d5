"""Generates the xArm7 + parallel-jaw (Franka hand) URDF/SRDF from files that ship in the mani-skill wheel.

Nothing is downloaded: the arm's meshes come from ``mani_skill/assets/robots/xarm7``, the hand's from
``mani_skill/assets/robots/panda/franka_description``. They are copied into a cache folder beside the
generated URDF (mplib 0.1.1 glues mesh paths onto the URDF's folder, so they must be relative) and each
collision mesh gets the ``<mesh>.convex.stl`` hull mplib expects, computed with trimesh on first use.
"""

from __future__ import annotations

import os
import shutil
import xml.etree.ElementTree as ET
from itertools import combinations
from pathlib import Path

import trimesh
from mani_skill import PACKAGE_ASSET_DIR

from manilong_ms.cache import atomic_write_text, cache_dir

URDF_VERSION = 1
ROBOT_DIR = Path(PACKAGE_ASSET_DIR) / "robots"
ARM_LINKS = ["link_base", "link1", "link2", "link3", "link4", "link5", "link6", "link7"]
TCP_OFFSET = 0.1034  # hand frame -> fingertip centre, as in ManiSkill's panda_v2.urdf

_HAND_XML = """
  <joint name="hand_joint" type="fixed">
    <parent link="link_eef"/><child link="hand"/><origin rpy="0 0 0" xyz="0 0 0"/>
  </joint>
  <link name="hand">
    <visual><geometry><mesh filename="meshes/visual/hand.glb"/></geometry></visual>
    <collision><geometry><mesh filename="meshes/collision/hand.stl"/></geometry></collision>
    <inertial><origin rpy="0 0 0" xyz="-0.01 0 0.03"/><mass value="0.73"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0025" iyz="0" izz="0.0017"/></inertial>
  </link>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed">
    <parent link="hand"/><child link="tcp"/><origin rpy="0 0 0" xyz="0 0 {tcp}"/>
  </joint>
  {fingers}
"""

_FINGER_XML = """
  <link name="{side}_finger">
    <visual><origin rpy="0 0 {vis_yaw}" xyz="0 0 0"/><geometry><mesh filename="meshes/visual/finger.glb"/></geometry></visual>
    <collision><origin rpy="0 0 0" xyz="0 {s}18.5e-3 11e-3"/><geometry><box size="22e-3 15e-3 20e-3"/></geometry></collision>
    <collision><origin rpy="0 0 0" xyz="0 {s}6.8e-3 2.2e-3"/><geometry><box size="22e-3 8.8e-3 3.8e-3"/></geometry></collision>
    <collision><origin rpy="{s}0.5235987755982988 0 0" xyz="0 {s}15.9e-3 28.35e-3"/><geometry><box size="17.5e-3 7e-3 23.5e-3"/></geometry></collision>
    <collision><origin rpy="0 0 0" xyz="0 {s}7.58e-3 45.25e-3"/><geometry><box size="17.5e-3 15.2e-3 18.5e-3"/></geometry></collision>
    <inertial><origin rpy="0 0 0" xyz="0 0 0"/><mass value="0.015"/>
      <inertia ixx="2.375e-06" ixy="0" ixz="0" iyy="2.375e-06" iyz="0" izz="7.5e-07"/></inertial>
  </link>
  <joint name="{side}_finger_joint" type="prismatic">
    <parent link="hand"/><child link="{side}_finger"/><origin rpy="0 0 0" xyz="0 0 0.0584"/>
    <axis xyz="0 {s}1 0"/><limit effort="100" lower="0.0" upper="0.04" velocity="0.2"/>{mimic}
    <dynamics damping="0.3"/>
  </joint>
"""


def _fingers_xml() -> str:
    left = _FINGER_XML.format(side="left", s="", vis_yaw=0, mimic="")
    right = _FINGER_XML.format(
        side="right", s="-", vis_yaw=3.141592653589793, mimic='<mimic joint="left_finger_joint"/>'
    )
    return left + right


def _copy_meshes(out: Path) -> None:
    (out / "meshes/collision").mkdir(parents=True, exist_ok=True)
    (out / "meshes/visual").mkdir(parents=True, exist_ok=True)
    hand_dir = ROBOT_DIR / "panda/franka_description/meshes"
    for link in ARM_LINKS:
        shutil.copyfile(ROBOT_DIR / f"xarm7/meshes/collision/{link}.obj", out / f"meshes/collision/{link}.obj")
        shutil.copyfile(ROBOT_DIR / f"xarm7/meshes/visual/{link}.glb", out / f"meshes/visual/{link}.glb")
        hull = trimesh.load(out / f"meshes/collision/{link}.obj", force="mesh").convex_hull
        hull.export(out / f"meshes/collision/{link}.obj.convex.stl")
    for name in ["hand.stl", "hand.stl.convex.stl"]:
        shutil.copyfile(hand_dir / "collision" / name, out / "meshes/collision" / name)
    for name in ["hand.glb", "finger.glb"]:
        shutil.copyfile(hand_dir / "visual" / name, out / "meshes/visual" / name)


def _srdf(tree: ET.ElementTree) -> str:
    """Disables collision checks between links at most two joints apart (they touch by design)."""
    parent = {j.find("child").get("link"): j.find("parent").get("link") for j in tree.getroot().iter("joint")}
    links = [link.get("name") for link in tree.getroot().iter("link") if link.find("collision") is not None]

    def ancestors(link: str) -> list[str]:
        chain = []
        while link in parent:
            link = parent[link]
            chain.append(link)
        return chain

    def near(a: str, b: str) -> bool:
        ca, cb = [a, *ancestors(a)], [b, *ancestors(b)]
        common = next(x for x in ca if x in cb)
        return ca.index(common) + cb.index(common) <= 3

    pairs = [(a, b) for a, b in combinations(links, 2) if near(a, b)]
    rows = "\n".join(f'  <disable_collisions link1="{a}" link2="{b}" reason="Adjacent"/>' for a, b in pairs)
    return f'<?xml version="1.0"?>\n<robot name="xarm7_gripper">\n{rows}\n</robot>\n'


def xarm7_urdf() -> Path:
    """Path of the generated URDF (its SRDF lies beside it), building it on first use."""
    out = cache_dir() / f"robots/xarm7_gripper_v{URDF_VERSION}"
    urdf = out / "xarm7_gripper.urdf"
    if urdf.exists() and urdf.with_suffix(".srdf").exists():
        return urdf
    tmp = out.with_name(out.name + f".tmp{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    _copy_meshes(tmp)
    arm = (ROBOT_DIR / "xarm7/xarm7.urdf").read_text()
    body = arm.replace('<robot name="xarm7">', '<robot name="xarm7_gripper">')
    body = body.replace("</robot>", _HAND_XML.format(tcp=TCP_OFFSET, fingers=_fingers_xml()) + "</robot>")
    atomic_write_text(tmp / urdf.name, body)
    atomic_write_text(tmp / urdf.with_suffix(".srdf").name, _srdf(ET.parse(tmp / urdf.name)))
    try:
        tmp.rename(out)
    except OSError:  # another process built it first
        shutil.rmtree(tmp, ignore_errors=True)
    return urdf
