"""DDS in tests stays on this computer: Cyclone on the loopback interface, unicast discovery,
and a fresh domain id per test so parallel runs do not hear each other."""

from __future__ import annotations

import itertools
import os
import random

import pytest

from waveman.ros2.dds import LOOPBACK_CONFIG

_ids = itertools.count(random.Random(os.getpid()).randrange(1, 60))


@pytest.fixture
def dds_domain(monkeypatch) -> int:
    """Loopback-only Cyclone config (for this process and the processes it starts); a domain id."""
    pytest.importorskip("cyclonedds")
    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_CONFIG)
    return 1 + next(_ids) % 100
