"""What the plant puts in one UDP datagram: a frame's messages back to back, in order, within the MTU."""
from __future__ import annotations

import socket
import time

import pytest
from support.plant import PlantProcess

from mavguide.mavlink.datagram import DatagramParser
from plant_sim.links import MAX_BATCH, _datagrams

pytestmark = pytest.mark.timeout(60)


def test_one_lockstep_frame_is_one_datagram_in_the_documented_order():
    """The frame the plant sends at its start (and re-sends while it waits) arrives as one datagram
    holding ODOMETRY, scen_t and LOCAL_POSITION_NED in that order, parsed whole by the node's parser."""
    plant = PlantProcess(["--lockstep"])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", plant.offboard_port))
    sock.settimeout(1.0)
    parser = DatagramParser()
    try:
        plant.start()
        deadline, orders = time.monotonic() + 30.0, []
        while time.monotonic() < deadline and len(orders) < 3:
            try:
                data, _ = sock.recvfrom(65535)
            except TimeoutError:
                continue
            parsed = parser.parse(data)
            assert parsed is not None, data
            types = [m.get_type() for m in parsed.messages]
            if "LOCAL_POSITION_NED" in types:
                orders.append(types)
        assert orders, plant.stderr()
        for types in orders:  # the first frame (with its streams) and the re-sends of the waiting state
            assert types[-3:] == ["ODOMETRY", "NAMED_VALUE_FLOAT", "LOCAL_POSITION_NED"], types
    finally:
        sock.close()
        plant.stop()
        plant._dir.cleanup()


def test_batches_keep_the_frames_whole_in_order_and_within_the_mtu():
    frames = [bytes([i]) * size for i, size in enumerate([600, 600, 300, 1472, 10, 280])]
    datagrams = _datagrams(frames)
    assert b"".join(datagrams) == b"".join(frames)
    assert all(len(d) <= MAX_BATCH for d in datagrams)
    assert [len(d) for d in datagrams] == [1200, 300, 1472, 290]
