"""The base of every ManiLong task: RLBench's table, the xArm7, the four-camera rig, decision-point point clouds.

Frames: the world origin is the workspace centre on the table top (RLBench's task base), +x points away from
the robot, +y to its left, z = 0 is the table surface. The robot base stands at ``ROBOT_BASE`` on the table.
RLBench puts the Panda's base 0.52 m behind the workspace centre; the xArm7 reaches about 0.65 m with a
top-down gripper against the Panda's 0.85 m, so it stands 0.45 m behind instead (see README).

Cameras (RLBench's exact static poses are not known; these views cover the workspace as its cameras do):

- ``front``: 1.1 m in front of the workspace centre, 0.8 m up, looking back and down at it, 40 degree fov;
- ``left_shoulder`` / ``right_shoulder``: high behind the robot, 0.45 m to each side, looking forward and
  down at the workspace, 60 degree fov;
- ``wrist``: on the hand, 10 cm behind the fingertips and 4 cm off-axis, looking along the approach, 60 degrees.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import Camera, CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building.ground import build_ground
from mani_skill.utils.geometry.rotation_conversions import quaternion_apply, quaternion_invert
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.link import Link
from mani_skill.utils.structs.pose import Pose

from manilong_ms.agents.planner import Box
from manilong_ms.agents.xarm7 import REST_QPOS, XArm7
from manilong_ms.assets.primitives import PART_SEPARATOR
from manilong_ms.geometry import compact, farthest_point_sample, voxel_downsample_mask
from manilong_ms.observation import Observation, PointCloud, Segmentation

ROBOT_BASE = sapien.Pose(p=[-0.45, 0.0, 0.0])
TABLE_HEIGHT = 0.752  # RLBench's table top above the floor
TABLE_HALF_SIZE = (0.675, 0.7, 0.02)  # x from -0.8 to 0.55, y +-0.7, 4 cm thick
TABLE_CENTER = (-0.125, 0.0, -0.02)
INTERACTIONS = {"SH": 3, "LH-1": 6, "LH-2": 9, "LH-3": 12}
"""the paper's levels and the physical interactions a task of each needs"""
STATIC_CAMERAS = {  # name: (eye, look-at target, vertical fov in degrees), world frame
    "front": ((1.1, 0.0, 0.8), (0.0, 0.0, 0.1), 40),
    "left_shoulder": ((-0.55, 0.45, 0.75), (0.1, -0.05, 0.0), 60),
    "right_shoulder": ((-0.55, -0.45, 0.75), (0.1, 0.05, 0.0), 60),
}


def points_to_world(frame: Pose, points: torch.Tensor) -> torch.Tensor:
    """Points given in each env's ``frame`` ((n, 3), the same in every env, or (num_envs, n, 3)) in the world
    frame, (num_envs, n, 3): an object's sample points where the object is."""
    q = frame.q[:, None].expand(-1, points.shape[-2], -1)
    return frame.p[:, None] + quaternion_apply(q, points.expand(q.shape[0], -1, -1))


def points_in_frame(frame: Pose, world: torch.Tensor) -> torch.Tensor:
    """World points (num_envs, ..., 3) in each env's ``frame``: the coordinates a success volume is defined in."""
    flat = world.reshape(world.shape[0], -1, 3)
    q = quaternion_invert(frame.q)[:, None].expand(-1, flat.shape[1], -1)
    return quaternion_apply(q, flat - frame.p[:, None]).reshape(world.shape)


def np_pose(obj, env_index: int = 0) -> sapien.Pose:
    """The pose of an actor, link or articulation in one env, as a ``sapien.Pose`` (for the planner)."""
    return sapien.Pose(obj.pose.p[env_index].cpu().numpy(), obj.pose.q[env_index].cpu().numpy())


@dataclass(frozen=True)
class PointCloudConfig:
    """How decision-point point clouds are made from the camera rig."""

    num_points: int = 4096
    voxel_size: float = 0.005
    workspace_min: tuple[float, float, float] = (-0.55, -0.5, -0.15)  # PerAct's bounds in our frame
    workspace_max: tuple[float, float, float] = (0.45, 0.5, 0.85)
    table_clearance: float = 0.005  # points lower than this above the table top are the table


@dataclass(frozen=True)
class TaskInfo:
    """Task metadata: paper level, number of physical interactions, variation count and names, the RLBench task
    it rebuilds and the paper's success (%) of every model on it (empty for a task the paper does not have)."""

    task_id: str
    level: str
    num_interactions: int
    num_variations: int
    variation_names: tuple[str, ...]
    rlbench: str
    paper: dict[str, float]


@dataclass(frozen=True)
class NearMiss:
    """A state edit of env 0 made right after a reset, and what ``evaluate()["success"]`` must then read: the
    object 2-3 cm outside the goal, on the wrong target, tilted, a distractor instead of the target (False), or
    a valid goal state (True). Every task declares a table of them (``near_misses``); one test runs them all."""

    name: str
    edit: Callable[[ManiLongEnv], None]
    success: bool


class ManiLongEnv(BaseEnv):
    """Base class of the ManiLong tasks. Subclasses set the class attributes below and implement
    ``_load_task``, ``_initialize_task``, ``evaluate``, ``planning_obstacles`` and ``task_state``."""

    SUPPORTED_ROBOTS = ["xarm7"]
    SUPPORTED_REWARD_MODES = ["normalized_dense", "dense", "sparse", "none"]
    agent: XArm7
    task_id: ClassVar[str] = ""
    level: ClassVar[str] = "SH"
    num_interactions: ClassVar[int] = 3
    variation_names: ClassVar[tuple[str, ...]] = ("default",)
    in_slice: ClassVar[bool] = False
    """one of the seven tasks of the vertical slice (``--suite slice``)"""
    paper: ClassVar[dict[str, float]] = {}
    """set by ``register_task`` from the paper's table"""
    rlbench: ClassVar[str] = ""
    symmetries: ClassVar[dict[str, int | tuple[int, str]]] = {}
    """the turns about an object's own axis that leave it looking the same: object (segment) name or fnmatch pattern
    -> order about its z axis (4: a square block, every quarter turn; 0: a cylinder standing on its base, any turn),
    or (order, axis) about its "x", "y" or "z" axis (a plate, a disc about its local x); objects not listed have
    none. The oracle offers a symmetric object's grasp and placement turned by them where the demo's cannot be
    reached; ``manilong diagnose`` counts a pose that differs from the oracle's by a turn about the vertical of its
    region's object as the same pose."""

    grip_axes: ClassVar[dict[str, str]] = {}
    """objects (segment names or fnmatch patterns) with a straight bar the gripper grips, -> the object-frame axis
    the bar runs along ("x", "y" or "z": a sliding door's upright handle, "z"): the hand may grip the bar turned
    about it, and where the demo's grip cannot be reached the oracle offers it turned so (about the bar's line
    through the grip point)."""

    @classmethod
    def grip_axis(cls, name: str) -> str | None:
        """The axis of ``name``'s bar (``grip_axes``), None when it has none."""
        return next((axis for pattern, axis in cls.grip_axes.items() if fnmatch.fnmatchcase(name, pattern)), None)

    @classmethod
    def symmetry(cls, name: str) -> tuple[int, str] | None:
        """``name``'s symmetry: (order, axis), None when it has none."""
        value = next((v for pattern, v in cls.symmetries.items() if fnmatch.fnmatchcase(name, pattern)), None)
        return value if value is None or isinstance(value, tuple) else (value, "z")

    @classmethod
    def symmetry_of(cls, name: str) -> int | None:
        """The order of ``name``'s symmetry about its z axis, the vertical of an object standing upright (0: any
        turn), None when it has none about that axis."""
        symmetry = cls.symmetry(name)
        return symmetry[0] if symmetry is not None and symmetry[1] == "z" else None

    layout_spins: ClassVar[tuple[str, ...]] = ()
    """symmetric objects (names or fnmatch patterns) whose turn about their symmetry axis the layout sets with the
    rest of the scene (a chess piece stands turned as on its home square, with the board): their true pose, not the
    symmetric equivalent nearest the demo's, says how the scene round them moved (``region_symmetry``)"""

    @classmethod
    def region_symmetry(cls, name: str) -> tuple[int, str] | None:
        """The symmetry the oracle leaves out of ``name``'s ground-truth motion when it carries an action relative to
        it: ``symmetry``, none for an object of ``layout_spins``. For a piece beside the square a placement goes to,
        the equivalent nearest the demo's pose, a quarter turn off the board's, put the target a square or two away."""
        if any(fnmatch.fnmatchcase(name, pattern) for pattern in cls.layout_spins):
            return None
        return cls.symmetry(name)

    hidden_at_reset: ClassVar[tuple[str, ...]] = ()
    """objects (segment names) the camera rig cannot see at reset: inside a closed appliance (the oven's rack and
    the tray on it)"""
    interchangeable: ClassVar[tuple[str, ...]] = ()
    """fnmatch patterns of objects that the success conditions do not tell apart (StackBlocks' four target cubes:
    any four stacked will do; StackCups' cups 1 and 3, nested in either order). ``manilong diagnose`` counts a pose
    relative to another object of the same pattern that has not moved yet as good as the oracle's relative to its
    own."""

    @classmethod
    def interchangeable_with(cls, name: str, names: Iterable[str]) -> list[str]:
        """The objects among ``names`` that ``name`` may be exchanged for (``interchangeable``), itself excluded."""
        pattern = next((p for p in cls.interchangeable if fnmatch.fnmatchcase(name, p)), None)
        return [] if pattern is None else [n for n in names if n != name and fnmatch.fnmatchcase(n, pattern)]

    task_state_tensors: ClassVar[tuple[str, ...]] = ()
    """per-env tensor attributes, (num_envs, ...), that ``evaluate`` reads besides the simulator's state and the
    variation (a sampled goal position, say): saved by ``get_state_dict``, restored by ``set_state_dict``. Which object
    is the target is better carried by its name (``target_peg`` placed at a random one of three places, not a random
    index into ``peg_0..2``): the oracle and the labels pair demo and live objects by segment name."""
    FALLEN_Z = -0.05
    """m: an object whose origin is this far below the table top has fallen off it (the episode has failed)"""

    def __init__(
        self,
        *args,
        robot_uids: str = "xarm7",
        variation: int | None = None,
        camera_resolution: int = 128,
        point_cloud: PointCloudConfig = PointCloudConfig(),
        reward_mode: str = "sparse",
        render_backend: str | None = None,
        **kwargs,
    ):
        # ManiSkill's default asks for sapien_cuda and warns in every process on a machine without CUDA
        render_backend = render_backend or ("gpu" if torch.cuda.is_available() else "cpu")
        if variation is not None and not 0 <= variation < len(self.variation_names):
            raise ValueError(f"{self.task_id}: variation {variation} out of range 0..{len(self.variation_names) - 1}")
        self.fixed_variation = variation
        self.camera_resolution = camera_resolution
        self.point_cloud_config = point_cloud
        super().__init__(*args, robot_uids=robot_uids, reward_mode=reward_mode, render_backend=render_backend, **kwargs)

    @classmethod
    def info(cls) -> TaskInfo:
        return TaskInfo(
            cls.task_id,
            cls.level,
            cls.num_interactions,
            len(cls.variation_names),
            cls.variation_names,
            cls.rlbench,
            dict(cls.paper),
        )

    # ------------------------------------------------------------------ scene
    @property
    def _default_sensor_configs(self):
        res = self.camera_resolution
        configs = [
            CameraConfig(name, sapien_utils.look_at(eye, target), res, res, np.deg2rad(fov), 0.01, 10)
            for name, (eye, target, fov) in STATIC_CAMERAS.items()
        ]
        wrist = sapien_utils.look_at(eye=[0.04, 0.0, 0.0], target=[0.04, 0.0, 1.0], up=[1.0, 0.0, 0.0])
        hand = self.agent.robot.links_map["hand"]
        return [*configs, CameraConfig("wrist", wrist, res, res, np.deg2rad(60), 0.01, 10, mount=hand)]

    @property
    def _default_human_render_camera_configs(self):
        # From the front left, 35 degrees up: the whole arm (its elbow rises to ~0.75 m), the workspace out to
        # x 0.4, y +-0.45 and the drawer chest on the robot's right, which from this side hides neither.
        pose = sapien_utils.look_at([1.16, 0.8, 1.24], [-0.05, -0.05, 0.2])
        return CameraConfig("render", pose, 512, 512, np.deg2rad(45), 0.01, 10)

    def _load_agent(self, options: dict):
        super()._load_agent(options, ROBOT_BASE)

    def _load_scene(self, options: dict):
        builder = self.scene.create_actor_builder()
        builder.add_box_collision(half_size=TABLE_HALF_SIZE)
        builder.add_box_visual(
            half_size=TABLE_HALF_SIZE, material=sapien.render.RenderMaterial(base_color=[0.72, 0.6, 0.45, 1])
        )
        for sx in (-1, 1):
            for sy in (-1, 1):
                leg = [
                    TABLE_CENTER[0] + sx * (TABLE_HALF_SIZE[0] - 0.05),
                    sy * (TABLE_HALF_SIZE[1] - 0.05),
                    -TABLE_HEIGHT / 2,
                ]
                builder.add_box_visual(
                    sapien.Pose(p=np.subtract(leg, TABLE_CENTER)), [0.025, 0.025, TABLE_HEIGHT / 2 - 0.02]
                )
        builder.initial_pose = sapien.Pose(p=TABLE_CENTER)
        self.table = builder.build_static(name="table")
        self.ground = build_ground(self.scene, altitude=-TABLE_HEIGHT)
        self._load_task(options)

    def _load_task(self, options: dict):
        raise NotImplementedError

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            b = len(env_idx)
            self.agent.reset(torch.tensor(REST_QPOS, dtype=torch.float32).expand(b, -1))
            self.agent.robot.set_pose(ROBOT_BASE)
            if not hasattr(self, "variation"):
                self.variation = torch.zeros(self.num_envs, dtype=torch.long)
            chosen = options.get("variation", self.fixed_variation)
            if chosen is None:
                self.variation[env_idx] = torch.randint(0, len(self.variation_names), (b,))
            else:
                if not 0 <= int(chosen) < len(self.variation_names):
                    raise ValueError(
                        f"{self.task_id}: variation {chosen} out of range 0..{len(self.variation_names) - 1}"
                    )
                self.variation[env_idx] = int(chosen)
            self._initialize_task(env_idx, options)

    def _initialize_task(self, env_idx: torch.Tensor, options: dict):
        raise NotImplementedError

    # ------------------------------------------------------------- interfaces
    def _get_obs_extra(self, info: dict):
        obs = dict(tcp_pose=self.agent.tcp.pose.raw_pose, gripper_opening=self.agent.gripper_opening)
        if self.obs_mode_struct.state:
            obs.update(self.task_observation())
        return obs

    def task_observation(self) -> dict[str, torch.Tensor]:
        """The task's part of the ``state`` observation, as ManiSkill's tasks give it: the pose of every object
        and fixture (``<name>_pose``), the root pose and joint positions of every other articulation, the
        variation (one-hot: which target) and the task's own state tensors."""
        obs = {}
        for name, actor in sorted(self.scene.actors.items()):
            if actor.px_body_type != "static":
                obs[f"{name}_pose"] = actor.pose.raw_pose
        for name, art in sorted(self.scene.articulations.items()):
            if art is not self.agent.robot:
                obs[f"{name}_pose"], obs[f"{name}_qpos"] = art.pose.raw_pose, art.get_qpos()
        obs["variation"] = torch.nn.functional.one_hot(self.variation, len(self.variation_names)).float()
        for name in self.task_state_tensors:
            obs[name] = getattr(self, name).float().reshape(self.num_envs, -1)
        return obs

    def get_state_dict(self):
        """ManiSkill's state (actors, articulations, controller) plus the task's (``task``: the variation and
        ``task_state_tensors``), so that a state restored into another episode evaluates the same."""
        state = super().get_state_dict()
        task = {name: getattr(self, name).clone() for name in self.task_state_tensors}
        state["task"] = dict(variation=self.variation.clone(), **task)
        return state

    def set_state_dict(self, state: dict, env_idx: torch.Tensor | None = None):
        state = dict(state)
        task = state.pop("task", {})
        super().set_state_dict(state, env_idx)
        rows = slice(None) if env_idx is None else env_idx
        for name, value in task.items():
            getattr(self, name)[rows] = value.to(self.device)[rows]

    def get_info(self) -> dict:
        info = super().get_info()
        info.setdefault("fail", self.objects_fallen())
        return info

    def unless_grasped(self, done: torch.Tensor, grasped: Callable[[], torch.Tensor]) -> torch.Tensor:
        """``done`` (num_envs,) where nothing is held: ``grasped()`` (num_envs,), a contact query, is costly and is
        asked only when some env is done."""
        return done & ~grasped() if bool(done.any()) else done

    def objects_fallen(self) -> torch.Tensor:
        """Whether any dynamic object has fallen off the table, (num_envs,): irrecoverable for every task."""
        fallen = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        for actor in self.scene.actors.values():
            if actor.px_body_type == "dynamic":
                fallen |= actor.pose.p[:, 2] < self.FALLEN_Z
        return fallen

    def compute_sparse_reward(self, obs, action, info: dict) -> torch.Tensor:
        return info["success"].float() - info["fail"].float()

    def compute_dense_reward(self, obs, action, info: dict) -> torch.Tensor:
        """The task's stages: one per interaction completed, plus up to one for closing in on the next sub-goal
        (1 - tanh(5 d), d in metres); success is worth ``num_interactions + 1``, a fall ``-1``."""
        stages, distance = self.stage_progress()
        reward = stages.float() + 1 - torch.tanh(5 * distance)
        reward = torch.where(info["success"], float(self.num_interactions + 1), reward)
        return torch.where(info["fail"], -1.0, reward)

    def compute_normalized_dense_reward(self, obs, action, info: dict) -> torch.Tensor:
        return self.compute_dense_reward(obs, action, info) / (self.num_interactions + 1)

    def planning_obstacles(self, env_index: int = 0) -> list[Box]:
        """Boxes for the motion planner (env ``env_index``): the table, plus the task's fixtures."""
        # 3 mm lower than the real top: the robot's base link stands on the table and would always collide
        return [Box("table", TABLE_HALF_SIZE, sapien.Pose(p=np.add(TABLE_CENTER, [0, 0, -0.003])))]

    def graspable_objects(self) -> dict[str, Actor | Link]:
        """What the gripper can hold, by name: every dynamic actor and every moving link with a shape of the task's
        articulations (used to record when the gripper really closes on or releases something)."""
        out: dict[str, Actor | Link] = {}
        for actor in self.scene.actors.values():
            if actor.px_body_type == "dynamic":
                out[actor.name.split(PART_SEPARATOR)[0]] = actor
        for art in self.scene.articulations.values():
            if art is not self.agent.robot:
                links = art.links[1:] if bool(art.fixed_root_link.any()) else art.links  # a rope's root is its tail
                out.update({link.name: link for link in links if link._bodies[0].get_collision_shapes()})
        return out

    def task_state(self) -> dict[str, Any]:
        """What the scripted solver needs to know about env 0 (object poses, targets)."""
        raise NotImplementedError

    def near_misses(self) -> list[NearMiss]:
        """The task's near-miss probes (see ``NearMiss``): at least one valid goal state and one near miss."""
        raise NotImplementedError

    def stage_progress(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Where every env is in the task, for the dense reward: (stages completed (num_envs,) float in
        0..num_interactions, distance in metres (num_envs,) from the thing being moved to its next sub-goal)."""
        raise NotImplementedError

    # ------------------------------------------------------------ point clouds
    def segmentation_names(self) -> dict[int, tuple[str, str]]:
        """id -> (name, class) for every actor and link in the scene."""
        out = {0: ("background", "background")}
        for seg_id, obj in self.drawn_objects().items():
            if isinstance(obj, Link):
                out[seg_id] = (obj.name, "robot" if obj.articulation is self.agent.robot else obj.articulation.name)
            elif isinstance(obj, Actor):
                name = obj.name.split(PART_SEPARATOR)[0]
                out[seg_id] = (name, self.object_class(name))
        return out

    def drawn_objects(self) -> dict[int, Actor | Link]:
        """Segmentation id -> actor or link, of those that have something to draw: a rope's shapeless knots
        never appear in an image."""
        return {
            seg_id: obj
            for seg_id, obj in self.segmentation_id_map.items()
            if not isinstance(obj, Link)
            or obj._objs[0].entity.find_component_by_type(sapien.render.RenderBodyComponent)
        }

    def segment_poses(self, env_index: int = 0) -> dict[str, np.ndarray]:
        """Name -> world pose (x, y, z, qw, qx, qy, qz) of every segmented actor and link that is not the robot's:
        the simulator's truth behind the segmentation (for demo records and the privileged oracle only)."""
        names = self.segmentation_names()
        return {
            names[seg_id][0]: obj.pose.raw_pose[env_index].cpu().numpy().astype(np.float64)
            for seg_id, obj in self.drawn_objects().items()
            if not (isinstance(obj, Link) and obj.articulation is self.agent.robot)
        }

    def object_class(self, name: str) -> str:
        """The class of an actor from its name (trailing indices dropped: ``cube_3`` -> ``cube``)."""
        return name.rstrip("0123456789").rstrip("_") or name

    def robot_segmentation_ids(self) -> torch.Tensor:
        return torch.tensor([link._objs[0].entity.per_scene_id for link in self.agent.robot.links], device=self.device)

    def capture_point_cloud(self) -> PointCloud:
        """Renders the camera rig now and returns the processed point clouds of all envs."""
        cfg = self.point_cloud_config
        self.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        xyz, rgb, seg = [], [], []
        for sensor in self.scene.sensors.values():
            if not isinstance(sensor, Camera):
                continue
            sensor.capture()
            images = sensor.get_obs(rgb=True, depth=False, position=True, segmentation=True)
            pos = images["position"].float()
            pos[..., :3] /= 1000.0
            depth_ok = pos[..., 2] < 0
            cam2world = sensor.get_params()["cam2world_gl"].to(pos.device)
            homo = torch.cat([pos[..., :3], torch.ones_like(pos[..., :1])], -1).reshape(pos.shape[0], -1, 4)
            xyz.append((homo @ cam2world.transpose(1, 2))[..., :3])
            rgb.append(images["rgb"][..., :3].reshape(pos.shape[0], -1, 3))
            seg.append(torch.where(depth_ok[..., None], images["segmentation"], 0).reshape(pos.shape[0], -1).long())
        xyz, rgb, seg = torch.cat(xyz, 1), torch.cat(rgb, 1), torch.cat(seg, 1)
        lo = torch.tensor(cfg.workspace_min, device=xyz.device)
        hi = torch.tensor(cfg.workspace_max, device=xyz.device)
        valid = (seg != 0) & (xyz >= lo).all(-1) & (xyz <= hi).all(-1) & (xyz[..., 2] > cfg.table_clearance)
        valid &= ~torch.isin(seg, self.robot_segmentation_ids().to(seg.device))
        valid = voxel_downsample_mask(xyz, valid, cfg.voxel_size)
        valid, xyz, rgb, seg = compact(valid, xyz, rgb, seg)
        # an env whose workspace is empty (everything knocked off the table) samples filler, marked ``empty``, so
        # that one such env does not fail the whole batch
        empty = ~valid.any(1)
        idx = farthest_point_sample(xyz, valid | empty[:, None], cfg.num_points)
        take = idx[..., None].expand(-1, -1, 3)
        return PointCloud(
            xyz=torch.gather(xyz, 1, take).float(),
            rgb=torch.gather(rgb, 1, take).to(torch.uint8),
            seg=torch.gather(seg, 1, idx).to(torch.int16),
            id_map=self.segmentation_names(),
            empty=empty,
        )

    def observe(self, env_index: int = 0) -> tuple[Observation, Segmentation]:
        """The decision-point observation of one env and, separately, its segmentation (with the objects' poses)."""
        return self.observations()[env_index]

    def observations(self) -> list[tuple[Observation, Segmentation]]:
        """``observe`` for every env, from one batched capture of the camera rig."""
        pc = self.capture_point_cloud()
        xyz, rgb, seg = pc.xyz.cpu().numpy(), pc.rgb.cpu().numpy(), pc.seg.cpu().numpy()
        keep = [slice(0, 0) if bool(e) else slice(None) for e in pc.empty.cpu()]
        qpos = self.agent.robot.get_qpos().cpu().numpy()
        tcp = self.agent.tcp.pose.to_transformation_matrix().cpu().numpy()
        opening = self.agent.gripper_opening.cpu().numpy()
        return [
            (
                Observation(
                    xyz=xyz[i][keep[i]],
                    rgb=rgb[i][keep[i]],
                    qpos=qpos[i],
                    tcp_pose=tcp[i],
                    gripper_opening=float(opening[i]),
                ),
                Segmentation(seg[i][keep[i]], pc.id_map, self.segment_poses(i)),
            )
            for i in range(self.num_envs)
        ]
