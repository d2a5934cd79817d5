"""Reading and stepping a task's scene in its tests: an actor's colour, holding the arm still."""

import sapien
import torch


def actor_color(actor) -> list[float]:
    """The RGB base colour of env 0's copy of ``actor``."""
    render = actor._objs[0].find_component_by_type(sapien.render.RenderBodyComponent)
    return list(render.render_shapes[0].material.base_color[:3])


def hold_still(env, steps: int) -> dict:
    """Steps a ``pd_joint_pos`` env ``steps`` times with the arm held where it is and the gripper open; returns the
    last step's info."""
    u = env.unwrapped
    hold = torch.cat([u.agent.robot.get_qpos()[0, :7], torch.ones(1)])
    info = {}
    for _ in range(steps):
        _, _, _, _, info = env.step(hold)
    return info
