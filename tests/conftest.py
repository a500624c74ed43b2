from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support.broker import Broker

# Modules whose tests run against the wall clock (real sockets, scaled clocks, subprocesses on
# real time): `make test` runs them one at a time after the others, which share every core
# (pytest-xdist), so that no simulated-time test competes with a real-time one for the CPU.
REALTIME_MODULES = (
    "test_bus",
    "test_client",
    "test_crazyflie_",
    "test_daemon",
    "test_link_limits",
    "test_loss_mavlink",
    "test_loop_operator",
    "test_mavlink_",
    "test_secure_bus",
    "test_web",
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        module = item.nodeid.split("::", 1)[0].rsplit("/", 1)[-1].removesuffix(".py")
        if module.startswith(REALTIME_MODULES):
            item.add_marker(pytest.mark.realtime)


@pytest.fixture(scope="session")
def broker(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Broker]:
    """One mosquitto broker for the whole test run (do not stop it in a test)."""
    instance = Broker(tmp_path_factory.mktemp("mosquitto"))
    instance.start()
    yield instance
    instance.stop()


@pytest.fixture
def own_broker(tmp_path: Path) -> Iterator[Broker]:
    """A broker of the test's own, which the test may stop and restart."""
    instance = Broker(tmp_path)
    instance.start()
    yield instance
    instance.stop()
