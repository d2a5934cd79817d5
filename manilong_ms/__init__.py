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

select_vulkan_driver()
