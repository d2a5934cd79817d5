"""manilong-ms: RLBench-Oneshot on ManiSkill3 and the ManiLong-Shot one-shot imitation method."""

import logging

from manilong_ms.vulkan import select_vulkan_driver

__version__ = "0.1.0"

_log = logging.getLogger("manilong_ms")
if not _log.handlers:
    _handler = logging.StreamHandler()
    _handler.setFormatter(logging.Formatter("%(name)s %(levelname)s: %(message)s"))
    _log.addHandler(_handler)
    _log.setLevel(logging.INFO)
    _log.propagate = False


class _Once(logging.Filter):
    """Each message once per process; ManiSkill's "not installed with git" (true of every wheel install) never."""

    def __init__(self):
        super().__init__()
        self.seen: set[str] = set()

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if "not installed with git" in message or message in self.seen:
            return False
        self.seen.add(message)
        return True


MANISKILL_LOGGER = "mani_skill "
"""the name ManiSkill 3.0.1 gives its logger (trailing space included); getLogger finds it before or after import"""
logging.getLogger(MANISKILL_LOGGER).addFilter(_Once())
select_vulkan_driver()

# last: the tasks import the package's modules; importing manilong_ms registers every task with ManiSkill and
# gymnasium, as importing mani_skill.envs does ManiSkill's (its tools then find ours by id)
import manilong_ms.tasks  # noqa: E402, F401
