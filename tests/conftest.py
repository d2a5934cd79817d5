import os

import pytest

os.environ.setdefault("WANDB_MODE", "offline")


@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory):
    """Generated robot assets go to a per-session cache unless the caller chose one."""
    if "MANILONG_CACHE_DIR" not in os.environ:
        os.environ["MANILONG_CACHE_DIR"] = str(tmp_path_factory.mktemp("manilong_cache"))
    yield
