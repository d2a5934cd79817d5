"""Where generated files live, and how they are written so that an interrupted run leaves no corrupt file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def cache_dir() -> Path:
    """Cache folder for generated assets (``$MANILONG_CACHE_DIR`` or ``~/.cache/manilong_ms``)."""
    path = Path(os.environ.get("MANILONG_CACHE_DIR", Path.home() / ".cache" / "manilong_ms"))
    path.mkdir(parents=True, exist_ok=True)
    return path


def atomic_write_text(path: Path, text: str) -> None:
    """Writes ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)
