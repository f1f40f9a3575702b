"""The SS node's recovery over real DDS, in real time (/time ticks): the DS's status and the
ECS queue reach the machine, and what it decides goes out on /apds/selected. A selection the
DS never took is sent again after resend_after; the AGV is taken as available when the DS
waits at the station and its word never came."""

from __future__ import annotations

import time

import pytest
from kit.waits import holds_within
from rclpy.node import Node
from std_msgs.msg import Float64

from apds_interfaces.msg import (
    Availability,
    DeliveryStatus,
    PackageQueue,
    PackageRequest,
    Selection,
)
from apds_ros2 import constants as c
from apds_ros2.qos import qos_for
from apds_ros2.scheduler.fcfs_node import FcfsSchedulerNode

pytestmark = pytest.mark.graph


def _package(pid: int) -> PackageRequest:
    return PackageRequest(id=pid, house_number=1, location_x=575.0, location_y=265.0,
                          delivery_time=1.0, deadline=300.0)


def test_the_ss_node_sends_a_lost_selection_again_and_trusts_the_ds_status(context, spinning):
    ss = FcfsSchedulerNode(context=context)
    peer = Node('ss_recovery_peer', context=context)
    pubs = {topic: peer.create_publisher(mtype, topic, qos_for(topic)) for topic, mtype in (
        (c.REQUEST, PackageQueue), (c.AVAILABLE, Availability), (c.DS_STATE, DeliveryStatus),
        (c.TIME, Float64))}
    got: list[Selection] = []
    peer.create_subscription(Selection, c.SELECTED, got.append, qos_for(c.SELECTED))
    spinning.add(ss, peer)
    ss.trigger_configure()
    ss.trigger_activate()
    assert holds_within(lambda: all(p.get_subscription_count() > 0 for p in pubs.values())
                 and peer.count_publishers(c.SELECTED) > 0)
    clock = {'t': 0.0, 'queue': PackageQueue(packages=[_package(1)])}

    def tick_until(predicate, sim_s: float) -> bool:
        """Tick /time (0.1 s of sim time, the queue with each) until ``predicate``."""
        end = clock['t'] + sim_s
        while clock['t'] < end - 1e-9:
            clock['t'] = round(clock['t'] + 0.1, 6)
            pubs[c.REQUEST].publish(clock['queue'])
            time.sleep(0.03)
            pubs[c.TIME].publish(Float64(data=clock['t']))
            if holds_within(predicate, timeout=0.05):
                return True
        return predicate()

    def status(phase: str, package_id: int = 0) -> None:
        pubs[c.DS_STATE].publish(DeliveryStatus(phase=phase, package_id=package_id,
                                                announced=phase == 'at_station'))
        time.sleep(0.3)        # heard before the next tick

    pubs[c.REQUEST].publish(clock['queue'])
    pubs[c.AVAILABLE].publish(Availability(available=True, time=0.0))
    status('at_station')
    assert tick_until(lambda: len(got) == 1, 3.0), 'the first selection'
    first = got[0]
    assert first.package.id == 1
    # The DS (restarted) waits at the station and never took it: sent again, resend_after on.
    assert tick_until(lambda: len(got) == 2, 3.0), 'selected again'
    assert got[1].package.id == 1 and got[1].time >= first.time + 1.0 - 1e-9
    assert ss.resent == 1
    # The DS took it: no more re-sends.
    status('to_house', package_id=1)
    assert not tick_until(lambda: len(got) > 2, 2.0)
    # Package 1 delivered, 2 queued; the DS waits at the station, but its "available" is
    # lost: after resend_after the SS takes the AGV as available and selects 2.
    clock['queue'] = PackageQueue(packages=[_package(2)])
    status('at_station')
    assert tick_until(lambda: len(got) == 3, 3.0), 'the AGV taken as available'
    assert got[2].package.id == 2
    assert ss.resent == 2
