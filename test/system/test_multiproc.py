"""One process per node (apds_ros2/system/multiproc.py): the same lockstep run gives the same
results file, byte for byte, as the in-process bring-up. A correctness test: nothing here is
timed."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml

from apds_interfaces.msg import ManagedNodeEvent
from apds_ros2 import constants as c
from apds_ros2.system import description as d
from apds_ros2.system.bringup import RunOptions, run_once
from apds_ros2.system.description import RESPAWN_JOIN_SETTLE_S
from apds_ros2.system.multiproc import (
    SUPERVISOR,
    ProcessOptions,
    Restart,
    commands,
    event_mark,
    match_marks,
    run_processes,
)
from apds_ros2.tools.bench import lock_free_domain

pytestmark = pytest.mark.system

# Two packages, the second with the earlier deadline, and a switch to EDF between them: the
# barrier, both SS nodes, the manager's hand-over and a pick-up all happen in 25 sim s.
SCENARIO = {
    'name': 'multiproc', 'algorithm': 'FCFS',
    'end': {'all_delivered': False, 'max_time': 25},
    'requests': [{'at': 0, 'delivery_time': 2, 'house': 1, 'deadline': 300},
                 {'at': 1, 'delivery_time': 1, 'house': 2, 'deadline': 100}],
    'switches': [{'at': 3, 'algorithm': 'EDF'}],
}


@pytest.fixture
def scenario(tmp_path: Path) -> str:
    path = tmp_path / 'multiproc.yaml'
    path.write_text(yaml.safe_dump(SCENARIO))
    return str(path)


def test_command_lines(scenario: str) -> None:
    o = ProcessOptions(scenario=scenario, algorithm=c.EDF, agv_overrides={'controller': 'tracker'})
    cmds = dict(commands(o, '/tmp/r.json'))
    assert list(cmds) == list(d.NAMES)
    sim = ' '.join(cmds[c.SIM_NODE])
    for part in ('-p mode:=lockstep', f'-p scenario_file:={scenario}', '-p algorithm:=EDF',
                 '-p results_file:=/tmp/r.json', '-p real_time_factor:=2.0', '--params-file'):
        assert part in sim
    assert 'lockstep:=' not in sim
    for node in (c.AGV_NODE, c.SS_FCFS_NODE, c.SS_EDF_NODE, c.DS_NODE, c.MANAGER_NODE):
        args = cmds[node]
        # every parameter file of config/ (each node takes its own section of each)
        assert args[args.index('--ros-args'):].count('--params-file') == len(d.PARAMETER_FILES)
        assert '-p' in args and 'lockstep:=true' in args
    assert 'controller:=tracker' in cmds[c.AGV_NODE]
    # The simulator owns the algorithm; the manager hears it on /algorithm. Its nodes are the
    # description's.
    assert not any(a.startswith('algorithm:=') for a in cmds[c.MANAGER_NODE])
    assert 'node_names:=[agv, ss_fcfs, ss_edf, ds]' in cmds[c.MANAGER_NODE]
    realtime = dict(commands(ProcessOptions(mode='realtime'), '/tmp/r.json'))
    assert 'lockstep:=false' in realtime[c.AGV_NODE]
    assert 'mode:=realtime' in realtime[c.SIM_NODE]


@pytest.mark.timeout(420)
def test_multiprocess_lockstep_gives_the_in_process_results_byte_for_byte(
        scenario: str, tmp_path: Path) -> None:
    single = tmp_path / 'in-process.json'
    run_once(RunOptions(scenario=scenario, algorithm=c.FCFS, results_file=str(single),
                        executor='events', timeout=180.0))
    # The console scripts as installed, on their default executor. In a domain of their own:
    # in-process runs of this pytest process may leave their lifecycle nodes' services in the
    # test's domain (docs/performance.md), and a manager in another process may then call one
    # of those, which never answers.
    domain, lock = lock_free_domain(exclude=(int(os.environ['ROS_DOMAIN_ID']),))
    try:
        run = run_processes(ProcessOptions(
            scenario=scenario, algorithm=c.FCFS, domain_id=domain,
            results_file=str(tmp_path / 'multi.json'), log_dir=str(tmp_path / 'logs'),
            timeout=300.0, start_timeout=150.0))
    finally:
        lock.close()
    assert run.results['complete'] is False and run.results['end']['reason']
    assert run.results['steps'] == 251
    assert any(p['picked_up'] is not None for p in run.results['packages'])
    assert (tmp_path / 'multi.json').read_bytes() == single.read_bytes()
    assert run.results_text == single.read_text()
    # Every process was there to the end and was stopped by SIGINT (SIGKILL only if stuck).
    assert {p.node for p in run.processes} == set(d.NAMES)
    for p in run.processes:
        assert p.ended_by in ('sigint', 'sigkill'), (p.node, p.ended_by, p.returncode)
        assert p.maxrss_kib > 0
    assert run.stepping is not None and run.first_step is not None


def test_respawn_command_lines(scenario: str) -> None:
    """respawn: the manager is told the nodes come back by themselves, and a restarted APDS
    node joins with the in-process respawn's join_settle; nothing else changes."""
    o = ProcessOptions(scenario=scenario, respawn=True,
                       manager_overrides={'heartbeat_period': 0.2})
    first = dict(commands(o, '/tmp/r.json'))
    again = dict(commands(o, '/tmp/r.json', restart=True))
    assert 'respawn:=external' in first[c.MANAGER_NODE]
    assert 'heartbeat_period:=0.2' in first[c.MANAGER_NODE]
    assert 'respawn:=external' not in dict(commands(ProcessOptions(), '/r.json'))[c.MANAGER_NODE]
    for node in d.MANAGED_NAMES:
        assert again[node] == [*first[node], '-p', f'join_settle:={RESPAWN_JOIN_SETTLE_S!r}']
    for node in (c.SIM_NODE, c.MANAGER_NODE):
        assert again[node] == first[node]
    with pytest.raises(ValueError, match='kills'):
        ProcessOptions(kills=[(10.0, c.MANAGER_NODE)])
    # Kills are timed by the supervisor as a member of the barrier.
    killing = dict(commands(ProcessOptions(respawn=True, kills=[(5.0, c.DS_NODE)]), '/r.json'))
    assert ('lockstep_participants:=[agv, ss_fcfs, ss_edf, ds, apds_lifecycle_manager, '
            f'{SUPERVISOR}]') in killing[c.SIM_NODE]
    members = ', '.join(d.LOCKSTEP_MEMBERS)        # without kills: the described members
    assert f'lockstep_participants:=[{members}]' in first[c.SIM_NODE]


def event(kind: int, node: str, stamp: float) -> ManagedNodeEvent:
    """A ManagedNodeEvent as the lifecycle manager publishes it, stamped ``stamp`` wall s."""
    msg = ManagedNodeEvent(kind=kind, node=node, reason='test')
    msg.stamp.sec = int(stamp)
    msg.stamp.nanosec = int((stamp - msg.stamp.sec) * 1e9)
    return msg


def test_the_manager_events_say_when_a_node_was_noticed_and_back() -> None:
    events = [event(ManagedNodeEvent.KIND_LOST, 'ds', 100.0),
              event(ManagedNodeEvent.KIND_RESPAWNED, 'ds', 103.5),
              event(ManagedNodeEvent.KIND_LOST, 'ss_edf', 110.0),
              event(ManagedNodeEvent.KIND_ANSWERS_AGAIN, 'ss_edf', 110.5),
              event(ManagedNodeEvent.KIND_RESPAWNED, 'ss_edf', 111.0),
              event(ManagedNodeEvent.KIND_RESPAWN_FAILED, 'agv', 112.0)]
    marks = [m for m in map(event_mark, events) if m is not None]
    assert [(n, k) for _, n, k in marks] == [('ds', 'lost'), ('ds', 'back'),
                                             ('ss_edf', 'lost'), ('ss_edf', 'back')]
    assert marks[1][0] == pytest.approx(103.5)
    ds = Restart(node='ds', old_pid=1, returncode=-9, ended_at=99.01, killed_at=99.0)
    edf = Restart(node='ss_edf', old_pid=2, returncode=1, ended_at=109.5)
    late = Restart(node='ds', old_pid=3, returncode=-9, ended_at=120.0, killed_at=120.0)
    match_marks([ds, edf, late], marks)
    assert ds.noticed_s == pytest.approx(1.0) and ds.recovered_s == pytest.approx(4.5)
    assert edf.noticed_s == pytest.approx(0.5) and edf.recovered_s == pytest.approx(1.5)
    assert late.lost_at is None and late.recovered_s is None


def test_a_missed_lost_event_is_not_borrowed_from_the_nodes_next_death() -> None:
    """Seen in CI: the first DS kill's LOST never reached the supervisor, which took the
    second kill's LOST (25 s later) for it and left the second one unmatched."""
    marks = [m for m in map(event_mark, [event(ManagedNodeEvent.KIND_LOST, 'ds', 125.0),
                                         event(ManagedNodeEvent.KIND_RESPAWNED, 'ds', 126.0)])
             if m is not None]
    first = Restart(node='ds', old_pid=1, returncode=-9, ended_at=100.0, killed_at=100.0)
    second = Restart(node='ds', old_pid=2, returncode=-9, ended_at=124.0, killed_at=124.0)
    match_marks([first, second], marks)
    assert first.lost_at is None and first.back_at is None
    assert second.noticed_s == pytest.approx(1.0) and second.recovered_s == pytest.approx(2.0)


@pytest.mark.timeout(60)
def test_the_supervisor_hears_the_manager_events_over_dds() -> None:
    """What the lifecycle manager publishes on /apds/lifecycle/events (here a stand-in node in
    a context of its own, another participant) reaches the supervisor's marks."""
    import time

    import rclpy
    from rclpy.context import Context

    from apds_ros2.qos import qos_for
    from apds_ros2.system.multiproc import SupervisorNode

    domain = int(os.environ['ROS_DOMAIN_ID'])
    watcher = SupervisorNode(domain, lockstep=True)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node('manager_stand_in', context=context)
        pub = node.create_publisher(ManagedNodeEvent, c.LIFECYCLE_EVENTS,
                                    qos_for(c.LIFECYCLE_EVENTS))
        deadline = time.monotonic() + 30.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            watcher.spin(0.05)
        now = time.time()
        pub.publish(event(ManagedNodeEvent.KIND_LOST, c.DS_NODE, now))
        pub.publish(event(ManagedNodeEvent.KIND_RESPAWNED, c.DS_NODE, now + 1.25))
        while len(watcher.marks) < 2 and time.monotonic() < deadline:
            watcher.spin(0.05)
        assert [(n, k) for _, n, k in watcher.marks] == [(c.DS_NODE, 'lost'),
                                                         (c.DS_NODE, 'back')]
        assert watcher.marks[1][0] - watcher.marks[0][0] == pytest.approx(1.25, abs=1e-6)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        watcher.close()
