import os
import stat

import pytest

from manilong_ms.cache import atomic_path, atomic_write_text


def test_atomic_writes_replace_whole_files_readable_as_a_plain_open_would_make_them(tmp_path):
    target = tmp_path / "results.json"
    old = os.umask(0o022)
    try:
        atomic_write_text(target, "first")
        assert target.read_text() == "first"
        assert stat.S_IMODE(target.stat().st_mode) == 0o644, "not private to the writer, as mkstemp would leave it"
        with pytest.raises(RuntimeError, match="interrupted"), atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    finally:
        os.umask(old)
    assert target.read_text() == "first", "an interrupted write leaves the old file"
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"], "and no temporary file"
