"""Each workaround of rclpy's internals (piezo_ros.nodes.rclpy_compat) still does what it is
for: an rclpy that moves one of them fails here by name."""
from __future__ import annotations

import os
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import rclpy
from ament_index_python.packages import get_package_share_directory
from rcl_interfaces.msg import SetParametersResult
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile
from ros_helpers import graph
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from piezo_ros.nodes import rclpy_compat
from piezo_ros.nodes.rclpy_compat import (RCLError, SetParametersService, now_ns,
                                          serialized_publish, take, take_clock, wants_info,
                                          with_info)

DEPTH = QoSProfile(depth=100)


def test_rcl_s_error_is_raised_as_rcl_error():
    context = Context()
    with pytest.raises(RCLError):
        rclpy.init(args=['--ros-args', '--params-file', '/nonexistent/params.yaml'],
                   context=context)


def test_take_empties_a_burst_without_waiting():
    with graph() as g:
        node = g.add(rclpy.create_node('taker', context=g.context))
        sub = node.create_subscription(Float64, 'burst', lambda _m: None, DEPTH, raw=True)
        pub = node.create_publisher(Float64, 'burst', DEPTH)
        g.wait_for(lambda: pub.get_subscription_count() > 0, what='the match')
        for k in range(5):
            pub.publish(Float64(data=float(k)))
        taken: list = []  # never spun: only take() can see them
        deadline = time.monotonic() + 10.0
        while len(taken) < 5 and time.monotonic() < deadline:
            if (item := take(sub)) is not None:
                taken.append(item)
        assert [len(item) for item in taken] == [2] * 5
        assert taken[-1][1]['publication_sequence_number'] > taken[0][1][
            'publication_sequence_number']
        assert take(sub) is None


def test_a_serialized_publish_sends_each_message_in_order():
    """The batch's messages cross DDS, in order, as Publisher.publish of the same bytes
    would send them; the publisher's handle is released after the batch."""
    from rclpy.serialization import serialize_message
    with graph() as g:
        node = g.add(rclpy.create_node('batcher', context=g.context))
        got: list[float] = []
        node.create_subscription(Float64, 'batch', lambda m: got.append(m.data), DEPTH)
        pub = node.create_publisher(Float64, 'batch', DEPTH)
        g.wait_for(lambda: pub.get_subscription_count() > 0, what='the match')
        values = [0.25 * k - 3.0 for k in range(7)]
        with serialized_publish(pub) as publish:
            for value in values:
                publish(serialize_message(Float64(data=value)))
        g.wait_for(lambda: len(got) == len(values), what='the batch')
        assert got == values
        node.destroy_publisher(pub)  # it waits for a handle that is held
        assert pub not in node.publishers


@pytest.mark.parametrize('executor', ['events', 'single'])
def test_with_info_gets_the_message_and_its_info_under_each_executor(executor):
    with graph(executor=executor) as g:
        node = g.add(rclpy.create_node('informed', context=g.context))
        got: list = []
        wants_info(node.create_subscription(Float64, 'info', with_info(
            lambda msg, info: got.append((msg.data, info))), DEPTH))
        pub = node.create_publisher(Float64, 'info', DEPTH)
        g.wait_for(lambda: pub.get_subscription_count() > 0, what='the match')
        pub.publish(Float64(data=2.5))
        g.wait_for(lambda: got, what='the message')
        assert got[0][0] == 2.5 and 'source_timestamp' in got[0][1]


class _Refusing(SetParametersService):
    def set_parameters(self, request, response):
        response.results = [SetParametersResult(successful=False, reason='the hook')
                            ] * len(request.parameters)
        return response


@pytest.mark.parametrize('service, reason', [(_Refusing, 'the hook'), (SetParametersService, '')])
def test_a_set_parameters_request_goes_to_the_hook(service, reason):
    """Overridden, the hook answers the request; not overridden, rclpy's own handling."""
    with graph() as g:
        node = g.add(rclpy.create_node('hooked', context=g.context,
                                       start_parameter_services=False))
        node.declare_parameter('gain', 1.0)
        served = service(node)
        assert served.node() is node
        client_node = g.add(rclpy.create_node('asker', context=g.context))
        client = AsyncParameterClient(client_node, 'hooked')
        g.wait_for(lambda: client.services_are_ready(), what='the parameter services')
        [result] = g.wait_future(client.set_parameters([Parameter('gain', value=3.0)])).results
        assert result.successful == (not reason) and result.reason == reason
        assert node.get_parameter('gain').value == (1.0 if reason else 3.0)


def test_a_taken_clock_has_no_clock_subscription_and_follows_its_callback():
    with graph() as g:
        node = g.add(rclpy.create_node('clocked', context=g.context, parameter_overrides=[
            Parameter('use_sim_time', value=True)]))
        assert '/clock' in {s.topic_name for s in node.subscriptions}
        source = take_clock(node)
        assert '/clock' not in {s.topic_name for s in node.subscriptions}
        source.clock_callback(Clock(clock=rclpy.time.Time(seconds=7).to_msg()))
        assert node.get_clock().now().nanoseconds == 7_000_000_000
        assert now_ns(node.get_clock()) == 7_000_000_000  # the simulated time too


def test_the_rclpy_checked_is_the_one_installed(monkeypatch):
    """A different rclpy: read the workarounds again and say so in RCLPY_CHECKED."""
    # make sets the venv as the ament prefix; a bare pytest in the venv finds it too
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.environ.get('AMENT_PREFIX_PATH') or sys.prefix)
    share = Path(get_package_share_directory('rclpy'))
    version = ET.parse(share / 'package.xml').getroot().findtext('version')
    assert version.startswith(rclpy_compat.RCLPY_CHECKED + '.'), version
