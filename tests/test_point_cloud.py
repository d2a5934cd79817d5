import gymnasium as gym
import numpy as np
import pytest
import sapien

from manilong_ms.assets.primitives import PART_SEPARATOR
from manilong_ms.observation import Observation
from manilong_ms.tasks import TASKS
from manilong_ms.tasks.base import PointCloudConfig


@pytest.fixture(scope="module", params=sorted(TASKS))
def env(request):
    e = gym.make(request.param, obs_mode="none", control_mode="pd_joint_pos")
    e.reset(seed=3)
    yield e
    e.close()


@pytest.fixture(scope="module")
def captured(env):
    """The camera rig's point cloud at reset, captured once per task (a capture costs up to a second)."""
    return env.unwrapped.capture_point_cloud()


def test_point_cloud_has_n_points_inside_the_workspace_and_none_on_robot_or_table(env, captured):
    base = env.unwrapped
    cfg = base.point_cloud_config
    pc = captured
    assert pc.xyz.shape == (1, cfg.num_points, 3) and pc.rgb.shape == (1, cfg.num_points, 3)
    assert pc.seg.shape == (1, cfg.num_points)
    xyz = pc.xyz[0].numpy()
    assert (xyz[:, 2] > cfg.table_clearance).all(), "no point on or under the table"
    assert (xyz >= np.array(cfg.workspace_min) - 1e-6).all() and (xyz <= np.array(cfg.workspace_max) + 1e-6).all()
    classes = {pc.id_map[int(i)][1] for i in np.unique(pc.seg[0].numpy())}
    assert "robot" not in classes and "table" not in classes and "ground" not in classes
    assert len(classes) >= 1
    robot_ids = set(base.robot_segmentation_ids().tolist())
    assert not robot_ids & set(pc.seg[0].tolist())


def test_every_task_object_is_seen(env, captured):
    base = env.unwrapped
    pc = captured
    seen = {pc.id_map[int(i)][0] for i in np.unique(pc.seg[0].numpy())}
    movable = {name for name, cls in pc.id_map.values() if cls not in ("robot", "table", "ground", "background")}
    # every object of the task is visible to the 4-camera rig, except at most one hidden one (a cube in a drawer)
    # and those the task declares hidden inside a closed appliance
    hidden = set(base.hidden_at_reset)
    assert hidden <= movable, f"declared hidden but not in the scene: {hidden - movable}"
    assert len(movable - seen - hidden) <= 1, f"not seen: {movable - seen}"


def test_no_object_is_flatter_than_the_table_clearance(env):
    """The point cloud drops what lies within ``table_clearance`` of the table top, so an object whose top is that low
    is never seen (BlockPyramid's 1 mm target plane left the pyramid's place unseen; ``test_every_task_object_is_seen``
    lets one object go unseen, as a cube in a closed drawer is)."""
    base = env.unwrapped
    clearance = base.point_cloud_config.table_clearance
    flat = set()
    for actor in base.scene.actors.values():
        name = actor.name.split(PART_SEPARATOR)[0]
        mesh = actor.get_first_collision_mesh(to_world_frame=True)
        if base.object_class(name) not in ("table", "ground") and mesh is not None and mesh.bounds[1][2] <= clearance:
            flat.add(name)
    assert not flat - set(base.hidden_at_reset), f"flatter than the table clearance ({clearance} m): {flat}"


def test_every_mark_on_the_table_is_seen(env, captured):
    """An actor with no collision shape (a zone's outline, a place mat) is there to be seen: the point cloud keeps it,
    unless the task declares it hidden. A mark flatter than the table clearance is not (SetTheTable's flat mat left
    the oracle placing the plate relative to a knife still on its holder)."""
    base = env.unwrapped
    marks = set()
    for name, actor in base.scene.actors.items():
        body = actor._objs[0].find_component_by_type(sapien.physx.PhysxRigidBaseComponent)
        if body is None or not body.collision_shapes:
            marks.add(name)
    seen = {captured.id_map[int(i)][0] for i in np.unique(captured.seg[0].numpy())}
    assert marks - set(base.hidden_at_reset) <= seen, f"marks the point cloud misses: {marks - seen}"


def test_observation_carries_no_segmentation(env):
    obs, seg = env.unwrapped.observe()
    assert isinstance(obs, Observation)
    assert not hasattr(obs, "seg") and not hasattr(obs, "ids")
    assert obs.xyz.dtype == np.float32 and obs.rgb.dtype == np.uint8 and obs.tcp_pose.shape == (4, 4)
    assert seg.ids.shape == (obs.xyz.shape[0],)


def test_point_count_is_configurable():
    e = gym.make("ManiLong-StackBlocks-v1", obs_mode="none", point_cloud=PointCloudConfig(num_points=512))
    e.reset(seed=0)
    assert e.unwrapped.capture_point_cloud().xyz.shape == (1, 512, 3)
    e.close()
