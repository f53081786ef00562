"""The node loads its kernels (the planner's and the state estimator's) while it waits for the vehicle,
not after the vehicle answered, nor at the flight's first measurement."""
from __future__ import annotations

import threading
import time

import pytest

from mavguide.guidance.closed_loop import filter_steps
from mavguide.guidance.planning import _plan
from mavguide.launcher import free_udp_port
from mavguide.node.config import NodeConfig
from mavguide.node.exits import NodeError
from mavguide.node.run import run_node

pytestmark = [pytest.mark.timeout(180), pytest.mark.slow]

WAIT = 60.0  # s the node waits for a vehicle that never comes (a fresh tree compiles the kernels meanwhile)


def test_the_kernels_load_while_no_vehicle_has_answered_yet():
    config = NodeConfig(mavlink=f"udpin:127.0.0.1:{free_udp_port()}", connect_timeout=WAIT)
    failed: list[BaseException] = []

    def node() -> None:
        try:
            run_node(config)
        except NodeError as exc:  # no vehicle: the connect timeout
            failed.append(exc)

    thread = threading.Thread(target=node)
    thread.start()
    try:
        deadline = time.monotonic() + WAIT - 5.0
        kernels = (_plan.plan_cold, filter_steps.mean_step, filter_steps.covariance_step, filter_steps.update_step)

        def loaded() -> list[str]:
            return [k.__name__ for k in kernels if k.loaded and k.dispatcher.signatures]

        while time.monotonic() < deadline and len(loaded()) < len(kernels):
            time.sleep(0.1)
        assert len(loaded()) == len(kernels), f"loaded during the wait: {loaded()} of {len(kernels)}"
    finally:
        thread.join()
    assert failed and "no" in str(failed[0]).lower(), failed
