"""The task registry: every ManiLong task id, its env class, its scripted solver, and the suites derived from
the tasks' metadata (level, interactions, the paper's figures from ``paper_results.csv``)."""

from __future__ import annotations

import csv
from collections.abc import Callable
from functools import cache
from pathlib import Path

from mani_skill.utils.registration import register_env

from manilong_ms.tasks.base import INTERACTIONS

TASKS: dict[str, type] = {}
SOLVERS: dict[str, Callable] = {}
PAPER_MODELS = {"manilong_shot": "ManiLong-Shot", "imop": "IMOP", "rvt2": "RVT2", "3dda": "3DDA", "arp": "ARP"}
"""the paper's models: column in paper_results.csv -> name in reports"""
SUITES = ("sh", "lh", "lh-1", "lh-2", "lh-3", "slice", "all")


class UnknownTaskError(ValueError):
    """The task id is not registered; the message lists the ones that are."""


class NoSolverError(LookupError):
    """The task has no scripted solver."""


def short_name(task_id: str) -> str:
    """``ManiLong-StackBlocks-v1`` -> ``StackBlocks`` (plots, captions, the paper's table)."""
    return task_id.removeprefix("ManiLong-").rsplit("-v", 1)[0]


@cache
def paper_table() -> dict[str, dict]:
    """The paper's row of every task by short name: level, interactions, RLBench file, success % per model."""
    with open(Path(__file__).with_name("paper_results.csv")) as f:
        rows = csv.DictReader(line for line in f if not line.startswith("#"))
        return {
            r["task"]: dict(
                level=r["level"],
                interactions=int(r["interactions"]),
                rlbench=r["rlbench"],
                figures={name: float(r[column]) for column, name in PAPER_MODELS.items()},
            )
            for r in rows
        }


def register_task(task_id: str, max_episode_steps: int):
    """Class decorator: registers a ManiLong task with ManiSkill (and gymnasium) and with ``TASKS``, after
    checking its metadata: a known level, the level's interaction count, named variations, and agreement with
    the paper's row where the paper has the task."""

    def wrap(cls):
        problems = []
        if cls.level not in INTERACTIONS:
            problems.append(f"level {cls.level!r} is not one of {', '.join(INTERACTIONS)}")
        elif cls.num_interactions != INTERACTIONS[cls.level]:
            need = INTERACTIONS[cls.level]
            problems.append(f"{cls.level} tasks have {need} interactions, not {cls.num_interactions}")
        names = cls.variation_names
        if not names or len(set(names)) != len(names):
            problems.append(f"variation_names must be distinct and non-empty, got {names!r}")
        row = paper_table().get(short_name(task_id))
        if row is not None and (row["level"], row["interactions"]) != (cls.level, cls.num_interactions):
            problems.append(
                f"the paper has it at {row['level']} with {row['interactions']} interactions, "
                f"the class says {cls.level} with {cls.num_interactions}"
            )
        if problems:
            raise ValueError(f"{task_id}: " + "; ".join(problems))
        cls.task_id = task_id
        cls.paper = dict(row["figures"]) if row else {}
        cls.rlbench = row["rlbench"] if row else ""
        TASKS[task_id] = cls
        return register_env(task_id, max_episode_steps=max_episode_steps)(cls)

    return wrap


def register_solver(task_id: str):
    """Function decorator: the scripted motion-planning solver of ``task_id``."""

    def wrap(fn):
        SOLVERS[task_id] = fn
        return fn

    return wrap


def get_task(task_id: str) -> type:
    if task_id not in TASKS:
        raise UnknownTaskError(f"unknown task id {task_id!r}; known tasks: {', '.join(sorted(TASKS))}")
    return TASKS[task_id]


def get_solver(task_id: str) -> Callable:
    get_task(task_id)
    if task_id not in SOLVERS:
        raise NoSolverError(
            f"{task_id} has no scripted solver: register one with @register_solver({task_id!r}) in its module"
        )
    return SOLVERS[task_id]


def suite_tasks(suite: str) -> list[str]:
    """The task ids of a suite, sorted: ``sh``, ``lh`` and ``lh-1/2/3`` by level, ``slice`` the vertical slice's
    tasks (``in_slice``), ``all`` every task."""
    if suite not in SUITES:
        raise ValueError(f"unknown suite {suite!r}; suites are {', '.join(SUITES)}")
    keep = {
        "sh": lambda c: c.level == "SH",
        "lh": lambda c: c.level.startswith("LH"),
        "slice": lambda c: c.in_slice,
        "all": lambda c: True,
    }.get(suite, lambda c: c.level == suite.upper())
    return sorted(t for t, cls in TASKS.items() if keep(cls))
