"""ManiLong tasks: importing this package imports every task module under ``short_horizon/`` and
``long_horizon/``, which registers each task with ManiSkill and gymnasium (adding a task is adding a file)."""

import importlib
import pkgutil

from manilong_ms.tasks import long_horizon, short_horizon
from manilong_ms.tasks.registry import SOLVERS, TASKS, get_solver, get_task  # noqa: F401

for _package in (short_horizon, long_horizon):
    for _module in sorted(pkgutil.iter_modules(_package.__path__), key=lambda m: m.name):
        importlib.import_module(f"{_package.__name__}.{_module.name}")
