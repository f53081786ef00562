"""The embedded cluster that does not answer in time: one line (ExecutorError), not a traceback."""
from __future__ import annotations

import pytest

from mavguide.executor import ExecutorError, open_client

pytestmark = pytest.mark.timeout(120)


def test_an_embedded_cluster_that_does_not_answer_in_time_is_one_clear_error():
    """As on a loaded machine, where its workers' TLS handshake outlasts the wait: a timeout of 1 ms."""
    with pytest.raises(ExecutorError) as caught:
        with open_client(None, 1, timeout=0.001):
            pytest.fail("the client connected within 1 ms")
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith("the embedded cluster of 1 worker(s) did not answer within 0.001 s"), message
