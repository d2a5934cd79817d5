"""ManiLong tasks: importing this package registers every task with ManiSkill and gymnasium."""

from manilong_ms.tasks.long_horizon import stack_blocks  # noqa: F401
from manilong_ms.tasks.registry import SOLVERS, TASKS, get_solver, get_task  # noqa: F401
from manilong_ms.tasks.short_horizon import open_drawer  # noqa: F401
