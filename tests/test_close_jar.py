import gymnasium as gym
import pytest
import torch
from mani_skill.utils.structs.pose import Pose
from scene_probes import actor_color

import manilong_ms.tasks  # noqa: F401
from manilong_ms.assets.colors import COLORS
from manilong_ms.assets.jar import JAR_HEIGHT, LID_HALF_HEIGHT
from manilong_ms.tasks.short_horizon.close_jar import JAR_MIN_DIST, JAR_SPAWN_HIGH, JAR_SPAWN_LOW
from manilong_ms.tasks.solver import run_solver

TASK = "ManiLong-CloseJar-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK, obs_mode="none", control_mode="pd_joint_pos")
    yield e
    e.close()


def _put_lid(env, jar, dx=0.0, dz=0.0):
    """Puts the lid on ``jar``'s neck, ``dx`` along world x and ``dz`` higher."""
    p = jar.pose.p[0].clone()
    p[0] += dx
    p[2] = JAR_HEIGHT + LID_HALF_HEIGHT + dz
    env.unwrapped.lid.set_pose(Pose.create_from_pq(p[None], torch.tensor([[1.0, 0.0, 0.0, 0.0]])))


def test_success_is_false_at_reset_and_jars_stay_in_their_region(env):
    variations = set()
    for seed in range(20):
        env.reset(seed=seed)
        u = env.unwrapped
        assert not u.evaluate()["success"].any(), f"success at reset for seed {seed}"
        xy = torch.stack([jar.pose.p[0, :2] for jar in u.jars])
        assert (xy >= torch.tensor(JAR_SPAWN_LOW) - 1e-6).all() and (xy <= torch.tensor(JAR_SPAWN_HIGH) + 1e-6).all()
        assert torch.linalg.norm(xy[0] - xy[1]) >= JAR_MIN_DIST - 1e-6
        variations.add(int(u.variation[0]))
    assert len(variations) > 5, "colour variations should be sampled"
    assert {v % 2 for v in variations} == {0, 1}, "both jars should be targets"


def test_variation_colours_the_target_jar(env):
    u = env.unwrapped
    for variation in (4, 7):
        env.reset(seed=0, options=dict(variation=variation))
        target, other = u.jars[variation % 2], u.jars[1 - variation % 2]
        assert actor_color(target) == pytest.approx(COLORS[variation][1])
        assert actor_color(other) != pytest.approx(COLORS[variation][1]), "the other jar must have another colour"
    with pytest.raises(ValueError, match="out of range"):
        env.reset(seed=0, options=dict(variation=20))


def test_a_held_lid_on_the_jar_does_not_count(env):
    u = env.unwrapped
    at_release = {}

    def record(label, collision):
        if label == "release_lid":
            at_release.update({k: bool(v[0]) for k, v in u.evaluate().items()})

    outcome = run_solver(env, 0, on_decision=record)
    assert at_release == dict(success=False, lid_on_jar=True), "the lid is on the jar but still grasped"
    assert outcome.success, "released, it must count"
