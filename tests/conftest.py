import os

import pytest
import sapien
import torch

import manilong_ms  # noqa: F401  (chooses the Vulkan driver before the first render system)

os.environ.setdefault("WANDB_MODE", "offline")


@pytest.fixture(scope="session", autouse=True)
def _render_context():
    """One render system alive for the whole session: SAPIEN's Vulkan context goes when the last render system
    does, and every env built after that pays its creation again (5 s on lavapipe at its first capture, against
    0.1 s with a context alive), which a test closing its env before the next one builds would pay every time.
    On the device the envs render with (``ManiLongEnv``: the CPU where there is no CUDA), as SAPIEN renders on one."""
    yield None if torch.cuda.is_available() else sapien.render.RenderSystem(sapien.Device("cpu"))


@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory):
    """Generated robot assets go to a per-session cache unless the caller chose one."""
    if "MANILONG_CACHE_DIR" not in os.environ:
        os.environ["MANILONG_CACHE_DIR"] = str(tmp_path_factory.mktemp("manilong_cache"))
    yield


@pytest.fixture(scope="session")
def oneshot_data(tmp_path_factory, worker_id):
    """``oneshot_data(task, split="oneshot")``: a dataset folder holding ``<task>/<split>/episode_000000.h5`` (for
    ``variations``: variation 0's), recorded once per test session and shared by every test and xdist worker
    (tests must not write into it)."""
    from filelock import FileLock

    from manilong_ms.cli import generate

    root = tmp_path_factory.getbasetemp()
    root = root if worker_id == "master" else root.parent  # the workers' common folder

    def get(task: str, split: str = "oneshot"):
        data = root / f"{split}-{task}"
        with FileLock(str(root / f"{split}-{task}.lock")):
            if not (data / task / split / "episode_000000.json").exists():
                generate(task, num_demos=1, split=split, out=data)
        return data

    return get


@pytest.hookimpl(tryfirst=True)  # before xdist's own hook reads the groups
def pytest_collection_modifyitems(config, items):
    """The tests that share one task's module-scoped ``env`` fixture form one xdist group: under ``--dist
    loadgroup`` (``make test``) one worker builds that env (and renders its cameras for the first time) instead
    of every worker that gets one of its tests."""
    for item in items:
        callspec = getattr(item, "callspec", None)
        if callspec is not None and "env" in callspec.params and item.get_closest_marker("xdist_group") is None:
            item.add_marker(
                pytest.mark.xdist_group(f"{item.module.__name__}:{callspec.params['env']}")
            )  # no ']': xdist reads a group after the last one


class FileProgress:
    """One line per test file as its last test ends (outcomes and seconds), so a long run shows where it is."""

    def __init__(self, terminal):
        self.terminal = terminal
        self.remaining: dict[str, int] = {}
        self.outcomes: dict[str, dict[str, str]] = {}
        self.seconds: dict[str, float] = {}
        self.files = 0

    def _count(self, nodeids) -> None:
        if self.remaining:  # every xdist worker reports the same collection
            return
        for nodeid in nodeids:
            path = nodeid.split("::")[0]
            self.remaining[path] = self.remaining.get(path, 0) + 1

    @pytest.hookimpl(optionalhook=True)  # an xdist hook: absent under -p no:xdist
    def pytest_xdist_node_collection_finished(self, node, ids):
        self._count(ids)

    def pytest_collection_finish(self, session):
        self._count(item.nodeid for item in session.items)

    def pytest_runtest_logreport(self, report):
        path = report.nodeid.split("::")[0]
        self.seconds[path] = self.seconds.get(path, 0.0) + report.duration
        seen = self.outcomes.setdefault(path, {})
        if report.when == "call" or report.outcome != "passed":
            seen[report.nodeid] = "error" if report.when != "call" and report.failed else report.outcome
        if report.when != "teardown" or path not in self.remaining:
            return
        self.remaining[path] -= 1
        if self.remaining[path] == 0:
            self.files += 1
            counts: dict[str, int] = {}
            for outcome in seen.values():
                counts[outcome] = counts.get(outcome, 0) + 1
            summary = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
            seconds = f"{self.seconds[path]:.0f} s of test time"
            if self.terminal._tw.width_of_current_line:  # after a row of progress dots
                self.terminal.write("\n")
            self.terminal.write_line(f"[{self.files}/{len(self.remaining)} files] {path}: {summary} ({seconds})")


@pytest.hookimpl(trylast=True)  # after pytest's terminal reporter is registered
def pytest_configure(config):
    if hasattr(config, "workerinput"):  # an xdist worker: one torch thread each, or the workers fight for the cores
        import torch

        torch.set_num_threads(1)
    terminal = config.pluginmanager.get_plugin("terminalreporter")
    if terminal is not None and not hasattr(config, "workerinput"):  # the controller (or a run without xdist)
        config.pluginmanager.register(FileProgress(terminal), "manilong-file-progress")
