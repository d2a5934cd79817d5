"""ManiLong tasks: importing this package registers every task with ManiSkill and gymnasium."""

from manilong_ms.tasks.long_horizon import (  # noqa: F401
    put_item_in_drawer,
    stack_blocks,
    stack_cups,
    take_item_out_of_drawer,
)
from manilong_ms.tasks.registry import SOLVERS, TASKS, get_solver, get_task  # noqa: F401
from manilong_ms.tasks.short_horizon import close_jar, meat_off_grill, open_drawer  # noqa: F401
