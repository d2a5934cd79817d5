"""ManiSkill's trajectory replay tool, with the ManiLong tasks registered.

Usage is exactly that of ``python -m mani_skill.trajectory.replay_trajectory``, e.g.::

    python -m manilong_ms.replay --traj-path demos/ManiLong-StackBlocks-v1/episode_000000.h5 -o pointcloud --save-traj
"""

from mani_skill.trajectory import replay_trajectory

import manilong_ms.tasks  # noqa: F401  (registers the tasks with ManiSkill)


def main(argv: list[str] | None = None) -> None:
    replay_trajectory.main(replay_trajectory.parse_args(argv))


if __name__ == "__main__":
    main()
