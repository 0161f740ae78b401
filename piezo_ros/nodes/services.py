"""Calling a service of another process, despite Fast-DDS dropping early responses."""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.client import Client

RETRY_S = 2.0  # a request unanswered this long is sent again


def call_again_until(client: Client, request: Any, spin: Callable[[], None],
                     took_effect: Callable[[], bool] = lambda: False,
                     timeout_s: float = 30.0) -> Any:
    """The response to request, or None if only took_effect() was seen.

    Fast-DDS drops a response when it has not matched the client's reply reader within
    100 ms (ros2/rmw_fastrtps#390), which a busy machine can take: while neither the
    response nor the effect of the request has come, it is sent again every RETRY_S.
    spin() runs the caller's executor once (and may raise). Raises TimeoutError.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        future = client.call_async(request)
        resend = min(time.monotonic() + RETRY_S, deadline)
        while time.monotonic() < resend:
            if future.done():
                return future.result()
            if took_effect():
                client.remove_pending_request(future)
                return None
            spin()
        client.remove_pending_request(future)
    raise TimeoutError(f'no response from {client.srv_name} in {timeout_s:g} s')
