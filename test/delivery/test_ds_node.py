"""The DS node over real DDS, in real time (/time ticks): selections reach the machine's
offer as they arrive (a repeat is taken once), its outputs go out as messages, and the stall
watchdog's command goes out on /apds/cmd; ``phase`` and ``reissued`` read what happened."""

from __future__ import annotations

import time

import pytest
from kit.waits import holds_within
from rclpy.node import Node
from std_msgs.msg import Float64

from apds_interfaces.msg import (
    AgvCommand,
    Availability,
    PackageQueue,
    PackageRequest,
    PickupRequest,
    Selection,
)
from apds_ros2 import constants as c
from apds_ros2.delivery.node import DeliveryNode
from apds_ros2.qos import qos_for
from apds_ros2.track.geometry import default_track

pytestmark = pytest.mark.graph


def test_the_ds_node_takes_a_selection_once_and_reissues_a_stalled_leg(context, spinning):
    track = default_track()
    house = track.houses[1]
    ds = DeliveryNode(context=context)
    peer = Node('ds_node_peer', context=context)
    pubs = {topic: peer.create_publisher(mtype, topic, qos_for(topic)) for topic, mtype in (
        (c.X_POSITION, Float64), (c.Y_POSITION, Float64), (c.ANGLE_POSITION, Float64),
        (c.TIME, Float64), (c.SELECTED, Selection), (c.REQUEST, PackageQueue))}
    heard: dict[str, list] = {c.CMD: [], c.PICKUP: [], c.AVAILABLE: []}
    for topic, mtype in ((c.CMD, AgvCommand), (c.PICKUP, PickupRequest),
                         (c.AVAILABLE, Availability)):
        peer.create_subscription(mtype, topic, heard[topic].append, qos_for(topic))
    spinning.add(ds, peer)
    ds.trigger_configure()
    ds.trigger_activate()
    assert holds_within(lambda: all(p.get_subscription_count() > 0 for p in pubs.values())
                 and all(peer.count_publishers(topic) > 0 for topic in heard))
    for topic, value in ((c.X_POSITION, track.pickup.x), (c.Y_POSITION, track.pickup.y),
                         (c.ANGLE_POSITION, 0.0)):
        pubs[topic].publish(Float64(data=value))
    clock = {'t': 0.0}

    def tick_until(predicate, sim_s: float) -> bool:
        end = clock['t'] + sim_s
        while clock['t'] < end - 1e-9:
            clock['t'] = round(clock['t'] + 0.1, 6)
            pubs[c.TIME].publish(Float64(data=clock['t']))
            if holds_within(predicate, timeout=0.05):
                return True
        return predicate()

    assert tick_until(lambda: heard[c.AVAILABLE], 2.0), 'available at the station'
    assert heard[c.AVAILABLE][0].available and ds.phase == 'at_station'
    package = PackageRequest(id=1, house_number=1, location_x=house.x, location_y=house.y,
                             delivery_time=1.0, deadline=300.0)
    pubs[c.REQUEST].publish(PackageQueue(packages=[package]))
    for _ in range(2):                                   # the second is a repeat
        pubs[c.SELECTED].publish(Selection(package=package, algorithm=c.FCFS))
    time.sleep(0.3)
    assert tick_until(lambda: heard[c.PICKUP], 2.0)
    assert [p.id for p in heard[c.PICKUP]] == [1]
    assert ds.phase == 'to_house'
    assert [k.seq for k in heard[c.CMD]] == [1]
    # The AGV never moves (the pose stays put): after stall_after (2 s) the leg again.
    assert tick_until(lambda: len(heard[c.CMD]) == 2, 4.0), 'the leg issued again'
    again = heard[c.CMD][1]
    assert again.seq == 2 and again.package_id == 1
    assert again.action in (AgvCommand.ACTION_START, AgvCommand.ACTION_TURN_AROUND)
    assert ds.reissued == 1
    assert [p.id for p in heard[c.PICKUP]] == [1], 'the repeat was not taken'
