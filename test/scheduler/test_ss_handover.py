"""The SS hand-over in real time: inputs an outgoing SS received but had no tick to react to
are in the snapshot it hands over (SchedulerNode.on_deactivate feeds them to the machine)."""

from __future__ import annotations

import pytest
from kit.waits import wait_until as _wait
from rclpy.node import Node

from apds_interfaces.msg import Availability, PackageQueue, PackageRequest
from apds_interfaces.srv import GetSchedulerState
from apds_ros2 import constants as c
from apds_ros2.qos import qos_for
from apds_ros2.scheduler.fcfs_node import FcfsSchedulerNode

pytestmark = pytest.mark.graph


def test_inputs_with_no_tick_before_deactivation_are_handed_over(context, spinning):
    ss = FcfsSchedulerNode(context=context)
    peer = Node('handover_peer', context=context)
    queue_pub = peer.create_publisher(PackageQueue, c.REQUEST, qos_for(c.REQUEST))
    avail_pub = peer.create_publisher(Availability, c.AVAILABLE, qos_for(c.AVAILABLE))
    snapshot = peer.create_client(GetSchedulerState, f'/{ss.get_name()}/{c.SS_GET_STATE[2:]}')
    spinning.add(ss, peer)
    ss.trigger_configure()
    ss.trigger_activate()
    assert _wait(lambda: queue_pub.get_subscription_count() > 0
                 and avail_pub.get_subscription_count() > 0)
    package = PackageRequest(id=7, house_number=1, location_x=575.0, location_y=265.0,
                             delivery_time=2.0, deadline=300.0, arrival_time=1.0)
    queue_pub.publish(PackageQueue(packages=[package]))
    avail_pub.publish(Availability(available=True, last_delivered_id=0, time=1.0))
    # No /time: the SS never reacts; it only buffers what it heard.
    assert _wait(lambda: ss.buffered)
    ss.trigger_deactivate()
    assert snapshot.wait_for_service(timeout_sec=10.0)
    future = snapshot.call_async(GetSchedulerState.Request())
    assert _wait(future.done)
    state = future.result().state
    assert [p.id for p in state.pending] == [7]
    assert state.agv_available
