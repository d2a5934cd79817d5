"""Command-line arguments checked before a command does anything: declared constraints on the arguments
(``Annotated[int, AtLeast(1)]``, ``Annotated[Path, OutDir()]``, ...), one line naming the argument and its problem.

``checked`` wraps a ``manilong`` command: before the command runs, every argument (and every field of a dataclass
argument, recursively) is checked against the constraints in its annotation, and every float must be finite.
A violation raises ``UsageError``, which the CLI prints as ``manilong: error: ...`` with exit code 2. tyro's own
parse errors are turned into the same one line (``one_line_parse_errors``).
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import os
import typing
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from tyro import _errors  # tyro's parse-error events, pinned with tyro's version in pyproject.toml
from tyro.conf import _markers
from tyro.conf._confstruct import _ArgConfig

from manilong_ms.tasks.registry import UnknownTaskError, get_task


class UsageError(ValueError):
    """A command-line argument is wrong; the message names the argument and the problem."""


@dataclass(frozen=True)
class AtLeast:
    """A number (or every number of a list) no smaller than ``low``."""

    low: float

    def check(self, name: str, value) -> None:
        for v in value if isinstance(value, list | tuple) else [value]:
            if not v >= self.low:  # also false for NaN
                raise UsageError(f"{name} must be at least {self.low}, got {v}")


@dataclass(frozen=True)
class Exists:
    """A path that exists; ``kind`` ``dir`` or ``file`` also asks for that kind."""

    kind: str = ""

    def check(self, name: str, value) -> None:
        for path in value if isinstance(value, list | tuple) else [value]:
            path = Path(path)
            if not path.exists():
                raise UsageError(f"{name}: {path} does not exist")
            if self.kind == "dir" and not path.is_dir():
                raise UsageError(f"{name}: {path} is a file, not a folder")
            if self.kind == "file" and not path.is_file():
                raise UsageError(f"{name}: {path} is a folder, not a file")


@dataclass(frozen=True)
class Output:
    """A path the command will write: a folder (``kind`` ``dir``) or a file, under a writable existing folder."""

    kind: str = "dir"

    def check(self, name: str, value) -> None:
        if value is None:
            return
        path = Path(value)
        if self.kind == "dir" and path.exists() and not path.is_dir():
            raise UsageError(f"{name}: {path} is a file, not a folder")
        if self.kind == "file" and path.is_dir():
            raise UsageError(f"{name}: {path} is a folder, not a file")
        parent = next(p for p in [path, *path.absolute().parents] if p.exists())
        if not parent.is_dir():
            raise UsageError(f"{name}: {path} cannot be made, {parent} is a file")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise UsageError(f"{name}: {parent} is not writable")


@dataclass(frozen=True)
class Task:
    """A registered task id (or a list of them)."""

    def check(self, name: str, value) -> None:
        for task in value if isinstance(value, list | tuple) else [value]:
            try:
                get_task(task)
            except UnknownTaskError as err:
                raise UsageError(f"{name}: {err}") from None


def _constraints(hint) -> list:
    return [m for m in getattr(hint, "__metadata__", ()) if hasattr(m, "check")]


def _flag(prefix: str, field: str, hint) -> str:
    """How the argument is spelled on the command line: ``--num-demos``, ``--optim.lr``, ``PATH``."""
    if _markers.Positional in getattr(hint, "__metadata__", ()):
        return field.upper()
    return f"--{prefix}{field.replace('_', '-')}"


def _prefix(prefix: str, field: str, hint) -> str:
    """The flag prefix of a dataclass argument's fields (``optim.``; none for ``tyro.conf.arg(name="")``)."""
    named = [m.name for m in getattr(hint, "__metadata__", ()) if isinstance(m, _ArgConfig)]
    return prefix if named and named[0] == "" else f"{prefix}{field.replace('_', '-')}."


def check_value(name: str, prefix: str, hint, value) -> None:
    """``value`` against the constraints of its annotation ``hint``; floats must be finite; a dataclass value's
    fields are checked in turn (their flags under ``prefix``)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise UsageError(f"{name} must be a finite number, got {value}")
    if value is not None:
        for constraint in _constraints(hint):
            constraint.check(name, value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        hints = typing.get_type_hints(type(value), include_extras=True)
        for f in dataclasses.fields(value):
            check_value(
                _flag(prefix, f.name, hints[f.name]),
                _prefix(prefix, f.name, hints[f.name]),
                hints[f.name],
                getattr(value, f.name),
            )


def checked(command: Callable) -> Callable:
    """``command`` with its arguments checked (see the module docstring) before it runs."""
    hints = typing.get_type_hints(command, include_extras=True)
    signature = inspect.signature(command)

    @functools.wraps(command)
    def run(*args, **kwargs):
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        for name, value in bound.arguments.items():
            hint = hints.get(name)
            check_value(_flag("", name, hint), _prefix("", name, hint), hint, value)
        return command(*args, **kwargs)

    return run


def _parse_error_line(event) -> str | None:
    """One line for a tyro parse failure, or None to let tyro print its own."""
    if isinstance(event, _errors.InvalidChoice):
        choices = ", ".join(event.choices)
        return f"{event.argument.display_name()}: invalid choice {event.value!r} (choose from {choices})"
    if isinstance(event, _errors.InstantiationFailure):
        name = event.argument.display_name() if event.argument is not None else event.prog
        return f"{name}: {event.message}"
    if isinstance(event, _errors.MissingArgs):
        return "missing " + ", ".join(a.arg.display_name() for a in event.missing_arguments)
    if isinstance(event, _errors.UnrecognizedArgs):
        return "unrecognized argument(s) " + " ".join(event.tokens) + f" (see {event.prog} --help)"
    if isinstance(event, _errors.MissingSubcommand):
        return f"{event.prog}: give a command: " + ", ".join(event.subcommand_spec.parser_from_name)
    if isinstance(event, _errors.BadValue):
        return f"{event.argument.display_name()}: missing or unexpected value"
    return None


@contextmanager
def one_line_parse_errors() -> Iterator[None]:
    """tyro's parse errors raised as ``UsageError`` (one line) instead of printed as a box."""

    def hook(event) -> None:
        line = _parse_error_line(event)
        if line is not None:
            raise UsageError(line)

    with _errors.on_parse_error(hook):
        yield
