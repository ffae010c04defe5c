"""arm_sim node, in-process; also demonstrates the fixtures of ``ros_helpers``."""

import pytest
from rclpy.node import Node
from ros_helpers import RosHarness
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros


@pytest.fixture
def ros():
    with RosHarness() as harness:
        yield harness


class _Echo(Node):
    """Tiny node for the harness self-test: a parameter, a topic echo, a service."""

    def __init__(self, *, node_name='echo', **kwargs):
        super().__init__(node_name, **kwargs)
        self.gain = self.declare_parameter('gain', 1.0).value
        self.calls = 0
        self.pub = self.create_publisher(Float64, 'out', 10)
        self.create_subscription(Float64, 'in', self._on_in, 10)
        self.create_service(Trigger, '~/count', self._on_count)

    def _on_in(self, msg):
        self.pub.publish(Float64(data=msg.data * self.gain))

    def _on_count(self, request, response):
        self.calls += 1
        response.success = True
        response.message = str(self.calls)
        return response


@pytest.mark.timeout(60)
def test_harness_nodes_topics_services_and_teardown():
    with RosHarness() as ros:
        echo = ros.make_node(_Echo, 'echo', {'gain': 3.0})
        assert echo.gain == 3.0
        out = ros.record(Float64, 'out')
        pub = ros.publisher(Float64, 'in')
        assert ros.wait_for_subscribers(pub, timeout=10.0)
        assert ros.wait_for(lambda: out.subscription.get_publisher_count() >= 1, 10.0)
        for value in (1.0, 2.0):
            pub.publish(Float64(data=value))
        assert out.wait_for_count(2, timeout=10.0)
        assert [m.data for m in out.messages] == [3.0, 6.0]
        assert len(out.receive_times) == 2
        first = ros.call_service(None, Trigger, '/echo/count', Trigger.Request())
        second = ros.call_service(None, Trigger, '/echo/count', Trigger.Request())
        assert (first.message, second.message) == ('1', '2')
        with pytest.raises(TimeoutError, match='/nobody/here'):
            ros.call_service(None, Trigger, '/nobody/here', Trigger.Request(), timeout=0.5)
        context = ros.context
        assert context.ok()
    assert not context.ok()
    assert ros.nodes == []
