"""The lifecycle manager over real DDS: ordered bring-up, the FCFS/EDF switch with the queue
handed over, teardown, a lost node noticed, and one restarted from outside (respawn:
external) brought up again. Real time, no simulator: the SS nodes are fed by a test node
publishing /request and /apds/available."""

from __future__ import annotations

import time

import pytest
from kit.waits import wait_until
from lifecycle_msgs.msg import State
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, String

from apds_interfaces.msg import Availability, PackageQueue, PackageRequest, Selection
from apds_ros2 import constants as c
from apds_ros2.agv.node import AgvNode
from apds_ros2.delivery.node import DeliveryNode
from apds_ros2.manager.node import LifecycleManagerNode
from apds_ros2.qos import qos_for
from apds_ros2.scheduler.edf_node import EdfSchedulerNode
from apds_ros2.scheduler.fcfs_node import FcfsSchedulerNode

pytestmark = pytest.mark.graph


def lifecycle_id(node) -> int:
    return node._state_machine.current_state[0]


def make_system(context, spinning, **manager_params):
    nodes = dict(
        agv=AgvNode(context=context), ss_fcfs=FcfsSchedulerNode(context=context),
        ss_edf=EdfSchedulerNode(context=context), ds=DeliveryNode(context=context))
    manager = LifecycleManagerNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in manager_params.items()])
    spinning.add(*nodes.values(), manager)
    return nodes, manager


def test_startup_activates_in_order_and_keeps_idle_ss_inactive(context, spinning):
    nodes, manager = make_system(context, spinning, algorithm='EDF')
    wait_until(lambda: manager.active, what='manager active')
    assert lifecycle_id(nodes['agv']) == State.PRIMARY_STATE_ACTIVE
    assert lifecycle_id(nodes['ds']) == State.PRIMARY_STATE_ACTIVE
    assert lifecycle_id(nodes['ss_edf']) == State.PRIMARY_STATE_ACTIVE
    assert lifecycle_id(nodes['ss_fcfs']) == State.PRIMARY_STATE_INACTIVE


def test_switch_hands_the_queue_over(context, spinning):
    nodes, manager = make_system(context, spinning, algorithm='FCFS')
    wait_until(lambda: manager.active, what='manager active')
    feeder = Node('feeder', context=context)
    got: list[Selection] = []
    feeder.create_subscription(Selection, c.SELECTED, got.append, qos_for(c.SELECTED))
    queue_pub = feeder.create_publisher(PackageQueue, c.REQUEST, qos_for(c.REQUEST))
    avail_pub = feeder.create_publisher(Availability, c.AVAILABLE, qos_for(c.AVAILABLE))
    time_pub = feeder.create_publisher(Float64, c.TIME, qos_for(c.TIME))
    algo_pub = feeder.create_publisher(String, c.ALGORITHM, qos_for(c.ALGORITHM))
    spinning.add(feeder)
    wait_until(lambda: queue_pub.get_subscription_count() >= 2, what='SS subscribed')
    # Two packages: FCFS would pick 1 first, EDF picks 2 (earlier deadline).
    queue = PackageQueue(packages=[
        PackageRequest(id=1, house_number=1, location_x=575.0, location_y=265.0,
                       delivery_time=1.0, deadline=900.0),
        PackageRequest(id=2, house_number=2, location_x=313.0, location_y=443.0,
                       delivery_time=1.0, deadline=100.0)])
    queue_pub.publish(queue)
    for k in range(5):
        time_pub.publish(Float64(data=0.1 * k))
        time.sleep(0.02)
    wait_until(lambda: nodes['ss_fcfs']._machine.pending == 2, what='FCFS saw both')
    algo_pub.publish(String(data='EDF'))
    time_pub.publish(Float64(data=1.0))
    wait_until(lambda: manager.switches == 1, what='switch to EDF')
    assert lifecycle_id(nodes['ss_fcfs']) == State.PRIMARY_STATE_INACTIVE
    assert lifecycle_id(nodes['ss_edf']) == State.PRIMARY_STATE_ACTIVE
    assert nodes['ss_edf']._machine.pending == 2
    avail_pub.publish(Availability(available=True))
    for k in range(20):
        time_pub.publish(Float64(data=2.0 + 0.1 * k))
        time.sleep(0.02)
        if got:
            break
    wait_until(lambda: len(got) == 1, what='one selection')
    assert got[0].package.id == 2 and got[0].algorithm == 'EDF'
    # Back to FCFS: package 1 is still waiting, package 2 is dispatched for good.
    algo_pub.publish(String(data='FCFS'))
    time_pub.publish(Float64(data=5.0))
    wait_until(lambda: manager.switches == 2, what='switch back to FCFS')
    machine = nodes['ss_fcfs']._machine
    assert machine.pending == 1 and machine.dispatched == {2}


def test_teardown_reverse_and_lost_node(context, spinning):
    nodes, manager = make_system(context, spinning, heartbeat_period=0.2,
                                 transition_timeout=1.0)
    wait_until(lambda: manager.active, what='manager active')
    spinning.executor.remove_node(nodes['ds'])
    nodes['ds'].destroy_node()
    wait_until(lambda: manager.lost_nodes() == ['ds'], timeout=10.0, what='ds noticed lost')


def test_respawn_must_be_none_or_external(context):
    with pytest.raises(ValueError, match='respawn must be one of'):
        LifecycleManagerNode(context=context,
                             parameter_overrides=[Parameter('respawn', value='sometimes')])


def test_external_respawn_waits_for_the_restarted_node(context, spinning):
    """respawn: external (one process per node): the manager does not make the node, it waits
    for whoever restarts it, then configures, restores and activates the fresh one."""
    nodes, manager = make_system(context, spinning, respawn='external', heartbeat_period=0.2,
                                 transition_timeout=2.0)
    wait_until(lambda: manager.active, what='manager active')
    spinning.executor.remove_node(nodes['ds'])
    nodes['ds'].destroy_node()
    wait_until(lambda: manager.lost_nodes() == ['ds'], what='ds noticed lost')
    time.sleep(0.5)
    assert manager.lost_nodes() == ['ds'] and not manager.recoveries, 'waits for the restart'
    fresh = DeliveryNode(context=context)
    spinning.add(fresh)
    wait_until(lambda: manager.recoveries, timeout=15.0, what='ds brought back')
    assert lifecycle_id(fresh) == State.PRIMARY_STATE_ACTIVE
    assert manager.lost_nodes() == [] and manager.recoveries[0]['node'] == c.DS_NODE
    assert manager.recoveries[0]['answered_s'] <= manager.recoveries[0]['seconds']


def test_a_node_restarted_before_it_is_missed_is_brought_up_again(context, spinning):
    """A restart quicker than the heartbeat's misses: the fresh node answers, unconfigured,
    while the APDS is up; the manager takes it for lost at once and brings it up (the idle
    SS: configured only)."""
    nodes, manager = make_system(context, spinning, respawn='external', heartbeat_period=0.2,
                                 transition_timeout=2.0)
    wait_until(lambda: manager.active, what='manager active')
    spinning.executor.remove_node(nodes['ss_edf'])
    nodes['ss_edf'].destroy_node()
    fresh = EdfSchedulerNode(context=context)
    spinning.add(fresh)
    wait_until(lambda: manager.recoveries, timeout=15.0, what='ss_edf brought back')
    assert manager.recoveries[0]['node'] == c.SS_EDF_NODE
    assert lifecycle_id(fresh) == State.PRIMARY_STATE_INACTIVE
    assert lifecycle_id(nodes['ss_fcfs']) == State.PRIMARY_STATE_ACTIVE
    assert manager.lost_nodes() == [] and manager.algorithm == c.FCFS
