"""The task registry: every ManiLong task id, its env class and its scripted solver."""

from __future__ import annotations

from collections.abc import Callable

from mani_skill.utils.registration import register_env

from manilong_ms.tasks.base import LEVELS

TASKS: dict[str, type] = {}
SOLVERS: dict[str, Callable] = {}


def register_task(task_id: str, max_episode_steps: int):
    """Class decorator: registers a ManiLong task with ManiSkill (and gymnasium) and with ``TASKS``."""

    def wrap(cls):
        if cls.level not in LEVELS:
            raise ValueError(f"{task_id}: level {cls.level!r} is not one of {LEVELS}")
        cls.task_id = task_id
        TASKS[task_id] = cls
        return register_env(task_id, max_episode_steps=max_episode_steps)(cls)

    return wrap


def register_solver(task_id: str):
    """Function decorator: the scripted motion-planning solver of ``task_id``."""

    def wrap(fn):
        SOLVERS[task_id] = fn
        return fn

    return wrap


class UnknownTaskError(ValueError):
    """The task id is not registered; the message lists the ones that are."""


def get_task(task_id: str) -> type:
    if task_id not in TASKS:
        raise UnknownTaskError(f"unknown task id {task_id!r}; known tasks: {', '.join(sorted(TASKS))}")
    return TASKS[task_id]


def get_solver(task_id: str) -> Callable:
    get_task(task_id)
    return SOLVERS[task_id]


def short_name(task_id: str) -> str:
    """``ManiLong-StackBlocks-v1`` -> ``StackBlocks`` (plots, captions)."""
    return task_id.removeprefix("ManiLong-").rsplit("-v", 1)[0]
