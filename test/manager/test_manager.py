"""The lifecycle manager over real DDS: bring-up activating the SS the latched /algorithm
names (and waiting without one), the FCFS/EDF switch with the queue handed over, teardown and
shutdown in reverse order through manage_nodes, a lost node noticed and told on
/apds/lifecycle/events, one respawned in process and one restarted from outside (respawn:
external) brought up again. Real time, no simulator: a test node publishes /algorithm (latched,
as the simulator does) and feeds the SS nodes /request and /apds/available."""

from __future__ import annotations

import threading
import time

import pytest
from kit.waits import wait_until
from lifecycle_msgs.msg import State, TransitionEvent
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from apds_interfaces.msg import (
    Availability,
    ManagedNodeEvent,
    PackageQueue,
    PackageRequest,
    Selection,
)
from apds_interfaces.srv import ManageNodes
from apds_ros2 import constants as c
from apds_ros2.agv.node import AgvNode
from apds_ros2.delivery.node import DeliveryNode
from apds_ros2.manager.node import LifecycleManagerNode
from apds_ros2.qos import qos_for
from apds_ros2.scheduler.edf_node import EdfSchedulerNode
from apds_ros2.scheduler.fcfs_node import FcfsSchedulerNode

pytestmark = pytest.mark.graph

ORDER = [c.AGV_NODE, c.SS_FCFS_NODE, c.SS_EDF_NODE, c.DS_NODE]


def lifecycle_id(node) -> int:
    return node._state_machine.current_state[0]


class Watcher:
    """A test node: publishes /algorithm latched (the simulator's part) and records the
    manager's health events and the managed nodes' transitions."""

    def __init__(self, context) -> None:
        self.node = Node('manager_test_watcher', context=context)
        self.algorithm = self.node.create_publisher(String, c.ALGORITHM, qos_for(c.ALGORITHM))
        self.health: list[ManagedNodeEvent] = []
        self.transitions: list[tuple[str, int]] = []   # (node, state entered), as they come
        self._lock = threading.Lock()
        self.node.create_subscription(ManagedNodeEvent, c.LIFECYCLE_EVENTS, self._on_health,
                                      qos_for(c.LIFECYCLE_EVENTS))
        for name in ORDER:
            self.node.create_subscription(
                TransitionEvent, c.under(name, c.LIFECYCLE_TRANSITION_EVENT),
                lambda ev, name=name: self._on_transition(name, ev), QoSProfile(depth=50))

    def _on_health(self, ev: ManagedNodeEvent) -> None:
        with self._lock:
            self.health.append(ev)

    def _on_transition(self, name: str, ev: TransitionEvent) -> None:
        with self._lock:
            self.transitions.append((name, int(ev.goal_state.id)))

    def kinds(self, node: str) -> list[int]:
        with self._lock:
            return [ev.kind for ev in self.health if ev.node == node]

    def order_of(self, entered: int) -> list[str]:
        """The nodes, in the order they entered the transition state ``entered``
        (rcl's events carry no transition id or time; each transition takes the manager a
        get_state, a change_state and a get_state, so they come well apart)."""
        with self._lock:
            return [name for name, state in self.transitions if state == entered]


def make_system(context, spinning, algorithm: str | None = c.FCFS, hook=None,
                **manager_params):
    nodes = dict(
        agv=AgvNode(context=context), ss_fcfs=FcfsSchedulerNode(context=context),
        ss_edf=EdfSchedulerNode(context=context), ds=DeliveryNode(context=context))
    watcher = Watcher(context)
    if algorithm is not None:
        watcher.algorithm.publish(String(data=algorithm))
    # A health check answered late on a loaded machine is not a lost node: a node that is
    # gone fails its check at once (its service vanishes), whatever the timeout.
    manager_params.setdefault('heartbeat_timeout', 2.0)
    manager = LifecycleManagerNode(context=context, respawn=hook, parameter_overrides=[
        Parameter(k, value=v) for k, v in manager_params.items()])
    spinning.add(*nodes.values(), watcher.node, manager)
    return nodes, manager, watcher


def call(spinning, node: Node, srv_type, name: str, request, timeout=30.0):
    client = node.create_client(srv_type, name)
    wait_until(client.service_is_ready, what=f'{name} available')
    future = client.call_async(request)
    wait_until(future.done, timeout=timeout, what=f'{name} answered')
    return future.result()


def test_startup_activates_the_ss_the_latched_algorithm_names(context, spinning):
    nodes, manager, _ = make_system(context, spinning, algorithm='EDF')
    wait_until(lambda: manager.active, what='manager active')
    assert manager.algorithm == c.EDF and manager.switches == 0
    assert lifecycle_id(nodes['agv']) == State.PRIMARY_STATE_ACTIVE
    assert lifecycle_id(nodes['ds']) == State.PRIMARY_STATE_ACTIVE
    assert lifecycle_id(nodes['ss_edf']) == State.PRIMARY_STATE_ACTIVE
    assert lifecycle_id(nodes['ss_fcfs']) == State.PRIMARY_STATE_INACTIVE


def test_startup_waits_for_the_simulator_s_algorithm(context, spinning):
    """Without /algorithm no SS is activated (nor anything after it); the first value that
    comes activates its SS, whatever its spelling ('fifo' is FCFS), and no switch follows."""
    nodes, manager, watcher = make_system(context, spinning, algorithm=None)
    wait_until(lambda: lifecycle_id(nodes['agv']) == State.PRIMARY_STATE_ACTIVE,
               what='the AGV active')
    time.sleep(1.5)
    assert not manager.active and manager.algorithm is None
    for name in ('ss_fcfs', 'ss_edf', 'ds'):
        assert lifecycle_id(nodes[name]) == State.PRIMARY_STATE_INACTIVE, name
    reply = call(spinning, watcher.node, Trigger, c.under(c.MANAGER_NODE, c.IS_ACTIVE),
                 Trigger.Request())
    assert not reply.success
    watcher.algorithm.publish(String(data=' fifo '))
    wait_until(lambda: manager.active, what='manager active')
    assert manager.algorithm == c.FCFS and manager.switches == 0
    assert lifecycle_id(nodes['ss_fcfs']) == State.PRIMARY_STATE_ACTIVE
    assert lifecycle_id(nodes['ss_edf']) == State.PRIMARY_STATE_INACTIVE
    assert lifecycle_id(nodes['ds']) == State.PRIMARY_STATE_ACTIVE
    reply = call(spinning, watcher.node, Trigger, c.under(c.MANAGER_NODE, c.IS_ACTIVE),
                 Trigger.Request())
    assert reply.success and reply.message == 'active, FCFS scheduling'


def test_switch_hands_the_queue_over(context, spinning):
    nodes, manager, watcher = make_system(context, spinning, algorithm='FCFS')
    wait_until(lambda: manager.active, what='manager active')
    feeder = Node('feeder', context=context)
    got: list[Selection] = []
    feeder.create_subscription(Selection, c.SELECTED, got.append, qos_for(c.SELECTED))
    queue_pub = feeder.create_publisher(PackageQueue, c.REQUEST, qos_for(c.REQUEST))
    avail_pub = feeder.create_publisher(Availability, c.AVAILABLE, qos_for(c.AVAILABLE))
    time_pub = feeder.create_publisher(Float64, c.TIME, qos_for(c.TIME))
    algo_pub = watcher.algorithm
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


def test_reset_and_shutdown_tear_down_in_reverse_order(context, spinning):
    """manage_nodes RESET deactivates the active nodes and cleans every node up, last first;
    SHUTDOWN then finalizes them, last first."""
    nodes, manager, watcher = make_system(context, spinning, heartbeat_period=0.0)
    wait_until(lambda: manager.active, what='manager active')
    wait_until(lambda: all(watcher.node.count_publishers(c.under(n, c.LIFECYCLE_TRANSITION_EVENT))
                           for n in ORDER), what='transition events heard')
    time.sleep(0.3)
    manage = c.under(c.MANAGER_NODE, c.MANAGE_NODES)
    reply = call(spinning, watcher.node, ManageNodes, manage,
                 ManageNodes.Request(command=ManageNodes.Request.RESET))
    assert reply.success, reply.message          # accepted: the command runs on
    wait_until(lambda: len(watcher.order_of(State.TRANSITION_STATE_CLEANINGUP)) == 4,
               what='four cleanups seen')
    wait_until(lambda: not manager.active and not manager.busy, what='RESET done')
    # ss_edf was never active (FCFS in force): it is only cleaned up.
    assert watcher.order_of(State.TRANSITION_STATE_DEACTIVATING) == [
        c.DS_NODE, c.SS_FCFS_NODE, c.AGV_NODE]
    assert watcher.order_of(State.TRANSITION_STATE_CLEANINGUP) == ORDER[::-1]
    for name, node in nodes.items():
        assert lifecycle_id(node) == State.PRIMARY_STATE_UNCONFIGURED, name
    reply = call(spinning, watcher.node, ManageNodes, manage,
                 ManageNodes.Request(command=ManageNodes.Request.SHUTDOWN))
    assert reply.success, reply.message
    shutdown = State.TRANSITION_STATE_SHUTTINGDOWN
    wait_until(lambda: len(watcher.order_of(shutdown)) == 4, what='four shutdowns seen')
    assert watcher.order_of(shutdown) == ORDER[::-1]
    for name, node in nodes.items():
        assert lifecycle_id(node) == State.PRIMARY_STATE_FINALIZED, name


def test_a_lost_node_is_told_on_lifecycle_events(context, spinning):
    nodes, manager, watcher = make_system(context, spinning, heartbeat_period=0.2,
                                          transition_timeout=1.0)
    wait_until(lambda: manager.active, what='manager active')
    spinning.executor.remove_node(nodes['ds'])
    nodes['ds'].destroy_node()
    wait_until(lambda: manager.lost_nodes() == ['ds'], timeout=10.0, what='ds noticed lost')
    wait_until(lambda: watcher.kinds(c.DS_NODE) == [ManagedNodeEvent.KIND_LOST],
               what='LOST on /apds/lifecycle/events')
    [lost] = [ev for ev in watcher.health if ev.node == c.DS_NODE]
    assert lost.reason == 'does not answer'
    assert abs(lost.stamp.sec + lost.stamp.nanosec * 1e-9 - time.time()) < 30.0


def test_a_node_killed_in_process_is_respawned_and_told(context, spinning):
    """With a respawn hook (one process): LOST, then RESPAWNED with since_lost > 0, the fresh
    DS active again (no step was run, so there was no checkpoint to give it)."""
    made: list[DeliveryNode] = []

    def respawn(name: str) -> bool:
        assert name == c.DS_NODE
        made.append(DeliveryNode(context=context))
        spinning.add(made[-1])
        return True

    nodes, manager, watcher = make_system(context, spinning, hook=respawn,
                                          heartbeat_period=0.2, transition_timeout=2.0)
    wait_until(lambda: manager.active, what='manager active')
    spinning.executor.remove_node(nodes['ds'])
    nodes['ds'].destroy_node()
    wait_until(lambda: manager.recoveries, timeout=20.0, what='ds respawned')
    wait_until(lambda: len(watcher.kinds(c.DS_NODE)) == 2, what='two health events')
    assert watcher.kinds(c.DS_NODE) == [ManagedNodeEvent.KIND_LOST,
                                        ManagedNodeEvent.KIND_RESPAWNED]
    back = watcher.health[-1]
    assert back.since_lost > 0 and back.detail == 'active; no checkpoint needed'
    assert back.since_lost == pytest.approx(manager.recoveries[0]['seconds'])
    assert lifecycle_id(made[0]) == State.PRIMARY_STATE_ACTIVE and manager.lost_nodes() == []


def test_a_respawn_that_fails_is_told(context, spinning):
    nodes, manager, watcher = make_system(context, spinning, hook=lambda name: False,
                                          heartbeat_period=0.2, transition_timeout=1.0)
    wait_until(lambda: manager.active, what='manager active')
    spinning.executor.remove_node(nodes['agv'])
    nodes['agv'].destroy_node()
    wait_until(lambda: ManagedNodeEvent.KIND_RESPAWN_FAILED in watcher.kinds(c.AGV_NODE),
               what='RESPAWN_FAILED')
    assert watcher.kinds(c.AGV_NODE)[0] == ManagedNodeEvent.KIND_LOST
    failed = [ev for ev in watcher.health if ev.kind == ManagedNodeEvent.KIND_RESPAWN_FAILED]
    assert failed[0].reason == 'cannot be respawned'


def test_respawn_must_be_none_or_external(context):
    with pytest.raises(ValueError, match='respawn must be one of'):
        LifecycleManagerNode(context=context,
                             parameter_overrides=[Parameter('respawn', value='sometimes')])


def test_external_respawn_waits_for_the_restarted_node(context, spinning):
    """respawn: external (one process per node): the manager does not make the node, it waits
    for whoever restarts it, then configures, restores and activates the fresh one."""
    nodes, manager, watcher = make_system(context, spinning, respawn='external',
                                          heartbeat_period=0.2, transition_timeout=2.0)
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
    wait_until(lambda: watcher.kinds(c.DS_NODE)[-1:] == [ManagedNodeEvent.KIND_RESPAWNED],
               what='RESPAWNED told')


def test_a_node_restarted_before_it_is_missed_is_brought_up_again(context, spinning):
    """A restart quicker than the heartbeat's misses: the fresh node answers, unconfigured,
    while the APDS is up; the manager takes it for lost at once and brings it up (the idle
    SS: configured only)."""
    nodes, manager, watcher = make_system(context, spinning, respawn='external',
                                          heartbeat_period=0.2, transition_timeout=2.0)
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
    wait_until(lambda: watcher.kinds(c.SS_EDF_NODE)[-1:] == [ManagedNodeEvent.KIND_RESPAWNED],
               what='RESPAWNED told')
    assert watcher.health[-1].detail.startswith('configured')


def test_manage_nodes_answers_at_once_and_one_command_at_a_time(context, spinning):
    """The answer says whether the command was accepted (it runs on after the answer: the
    EventsExecutor cannot answer a service from a coroutine); none is taken while another
    command, a bring-up or a switch is under way."""
    _nodes, manager, watcher = make_system(context, spinning, heartbeat_period=0.0)
    wait_until(lambda: manager.active and not manager.busy, what='manager active')
    manage = c.under(c.MANAGER_NODE, c.MANAGE_NODES)
    manager.busy = True                       # as during a switch
    reply = call(spinning, watcher.node, ManageNodes, manage,
                 ManageNodes.Request(command=ManageNodes.Request.PAUSE))
    assert not reply.success and 'under way' in reply.message
    manager.busy = False
    reply = call(spinning, watcher.node, ManageNodes, manage,
                 ManageNodes.Request(command=ManageNodes.Request.PAUSE))
    assert reply.success and reply.message == 'PAUSE started'
    wait_until(lambda: not manager.active and not manager.busy, what='PAUSE done')
    reply = call(spinning, watcher.node, ManageNodes, manage, ManageNodes.Request(command=99))
    assert not reply.success and 'unknown command' in reply.message
