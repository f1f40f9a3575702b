"""Faults across processes: each managed APDS node's process is SIGKILLed mid-delivery and
the run completes with every package delivered exactly once.

One node per process (apds_ros2/system/multiproc.py), lockstep. The supervisor restarts a managed
node's process when it dies (launch's ``respawn``, with the join_settle of an in-process
respawn); the lifecycle manager, a process of its own run with ``respawn:=external``, finds
the node lost by its heartbeat, waits for the fresh one, configures it, loads the checkpoint
the old one published and activates it. The supervisor joins the lockstep barrier to time the
kills (each lands on its planned step, whatever the load), and learns from the manager's
ManagedNodeEvent messages when the manager noticed each and had the node back.

What lockstep makes exact, and the one tolerance: the world cannot step while a member is
missing (no ack), so a DS or SS that dies and comes back with its checkpoint changes nothing:
every event up to the AGV kill is the fault-free run's, to the 0.1 s step. A restarted AGV
comes back standing (it does not take its predecessor's latched command for a new one), and
the DS issues the leg again once the AGV has stood ``stall_after`` (2 s of sim time). The AGV
is killed in the middle of a straight (heading fixed, 30 ft/s), where standing and starting
again only delays the rest of the run: every later event is the fault-free one shifted by one
common delay, the time the AGV stood. Killed at the end of a turn, it would resume on another
heading, depending on whether its last command went out before the SIGKILL (a step either
way), and the rest of the run would differ by seconds (seen: -9.5 s to +3.2 s).
The fault-free times come from the offline composition, which lockstep makes identical to the
ROS graph (test/system/test_reliability_faults.py, test/system/test_multiproc.py)."""

from __future__ import annotations

import json
import os

import pytest
import yaml

from apds_ros2 import constants as c
from apds_ros2.system.multiproc import MultiprocRun, ProcessOptions, run_processes
from apds_ros2.system.offline import OfflineOptions, run_offline
from apds_ros2.tools.bench import lock_free_domain

pytestmark = pytest.mark.system

# The FOUR scenario of test/system/test_reliability_faults.py. Fault-free: picked up at 1.1, 70.0,
# 131.1, 261.0 s, dropped off at 29.2, 101.4, 199.5, 294.0 s (FCFS).
FOUR = {'name': 'four', 'algorithm': 'FCFS', 'end': {'max_time': 1500},
        'requests': [{'at': 1, 'delivery_time': 2, 'house': 2, 'deadline': 300},
                     {'at': 2, 'delivery_time': 2, 'house': 3, 'deadline': 600},
                     {'at': 3, 'delivery_time': 1, 'house': 1, 'deadline': 900},
                     {'at': 4, 'delivery_time': 1, 'house': 2, 'deadline': 950}]}
# (sim s, node): the DS carrying package 1, the AGV carrying package 3 (on the straight of
# 131.2-134.4 s, out of the station), the active and the idle SS while package 3 is out and 4
# waits, the DS again carrying package 4.
AGV_KILL = 132.3
AGV_KILL_LATEST = 133.8    # the AGV must stop (a step or two after the kill) before 134.4 s
KILLS = [(15.0, c.DS_NODE), (AGV_KILL, c.AGV_NODE), (150.0, c.SS_FCFS_NODE),
         (165.0, c.SS_EDF_NODE), (280.0, c.DS_NODE)]
STALL_AFTER_S = 2.0        # the DS's stall_after: sim s a standing AGV waits for its leg again
HEARTBEAT_S = 0.2          # the manager's heartbeat_period here (lost after 2 misses of 0.5 s)
NOTICED_WITHIN_S = 5.0     # wall s from SIGKILL to the manager's LOST event (seen: 1.1-2.1)
RECOVERED_WITHIN_S = 20.0  # wall s from SIGKILL to the node active again (seen: 1.6-5.6)


def event_times(results: dict) -> list[tuple[float, int, str]]:
    """(sim s, package, kind) of every pick-up and drop-off, in time order."""
    return sorted((round(e['time'], 3), e['package_id'], e['kind'])
                  for e in results['events'] if e['kind'] in ('picked_up', 'delivered'))


@pytest.fixture(scope='module')
def fault_free() -> dict:
    return run_offline(OfflineOptions(scenario=FOUR))


@pytest.fixture(scope='module')
def faulty(tmp_path_factory: pytest.TempPathFactory) -> MultiprocRun:
    """One run of FOUR with the KILLS; its figures are printed and left in figures.json."""
    tmp = tmp_path_factory.mktemp('multiproc-faults')
    path = tmp / 'four.yaml'
    path.write_text(yaml.safe_dump(FOUR))
    # A domain of its own, as test/system/test_multiproc.py explains.
    domain, lock = lock_free_domain(exclude=(int(os.environ['ROS_DOMAIN_ID']),))
    try:
        run = run_processes(ProcessOptions(
            scenario=str(path), domain_id=domain, results_file=str(tmp / 'results.json'),
            log_dir=str(tmp / 'logs'), timeout=240.0, start_timeout=150.0,
            respawn=True, respawn_limit=2, kills=KILLS,
            manager_overrides={'heartbeat_period': HEARTBEAT_S},
            # A restart takes seconds of wall time: keep every member in the barrier meanwhile.
            sim_overrides={'lockstep_ack_timeout': 30.0}))
    finally:
        lock.close()
    (tmp / 'figures.json').write_text(json.dumps(run.figures(), indent=1) + '\n')
    print(json.dumps(run.figures(), indent=1))
    return run


def test_the_kills_fall_mid_delivery_and_the_agv_kill_on_a_straight(fault_free):
    """Each kill time lies while a package is on the AGV in the fault-free run; around the
    AGV's (a second of slack for the kill to land) the AGV drives straight on."""
    rides = [(p['picked_up'], p['dropped_off']) for p in fault_free['packages']]
    for at, node in KILLS:
        assert any(up < at < down for up, down in rides), (at, node)
    t, x, y, theta = (fault_free['trace_columns'].index(k) for k in ('t', 'x', 'y', 'theta'))
    near = [row for row in fault_free['trace'] if AGV_KILL - 1.0 <= row[t] <= AGV_KILL + 2.0]
    assert len({round(row[theta], 9) for row in near}) == 1, 'heading fixed'
    assert len({(round(row[x], 6), round(row[y], 6)) for row in near}) == len(near), 'moving'


@pytest.mark.timeout(300)
def test_each_node_killed_comes_back_and_every_package_is_delivered_once(faulty: MultiprocRun):
    f = faulty.figures()
    r = faulty.results
    assert r['complete'] and r['end']['reason']
    assert f['requested'] == f['delivered'] == 4
    assert f['lost'] == 0 and f['duplicates'] == 0
    picked = [e['package_id'] for e in r['events'] if e['kind'] == 'picked_up']
    assert sorted(picked) == [1, 2, 3, 4], 'each package picked up once'
    # Every kill injected, noticed by the manager and recovered, within bounds.
    assert f['kills_injected'] == f['kills_survived'] == f['restarts'] == len(KILLS)
    assert [k['node'] for k in f['per_kill']] == [node for _, node in KILLS]
    for k in f['per_kill']:
        assert k['sim_s'] >= k['planned_sim_s']
        if k['node'] == c.AGV_NODE:     # else the supervisor was starved: not an APDS fault
            assert k['sim_s'] <= AGV_KILL_LATEST, f'the AGV kill landed late, off the straight: {k}'
        assert 0.0 < k['noticed_s'] < NOTICED_WITHIN_S, k
        assert k['noticed_s'] < k['recovered_s'] < RECOVERED_WITHIN_S, k
    # Still mid-delivery when the kill landed (in the faulty run's own times).
    rides = [(p['picked_up'], p['dropped_off']) for p in r['packages']]
    for k in f['per_kill']:
        assert any(up < k['sim_s'] < down for up, down in rides), k
    assert not [e for e in r['events'] if e['kind'] == 'lockstep_dropped']
    # Each killed process ended by the SIGKILL; its successor ran to the end of the run.
    killed = [p for p in faulty.processes if p.ended_by == 'killed']
    assert sorted(p.node for p in killed) == sorted(node for _, node in KILLS)
    assert all(p.returncode == -9 for p in killed)
    for node in {node for _, node in KILLS}:
        last = faulty.record(node)
        assert last.ended_by in ('sigint', 'sigkill')
        assert last.incarnation == sum(n == node for _, n in KILLS)


@pytest.mark.timeout(300)
def test_the_drop_offs_are_the_fault_free_ones_but_for_the_agv_stall(faulty, fault_free):
    """Exact up to the AGV kill; after it, one common shift: the time the AGV stood."""
    got, want = event_times(faulty.results), event_times(fault_free)
    assert [(p, k) for _, p, k in got] == [(p, k) for _, p, k in want], 'same order'
    before = [(g, w) for (g, _, _), (w, _, _) in zip(got, want, strict=True) if w < AGV_KILL]
    after = [(g, w) for (g, _, _), (w, _, _) in zip(got, want, strict=True) if w > AGV_KILL]
    assert before and after
    assert all(g == pytest.approx(w, abs=1e-6) for g, w in before)
    shift = after[0][0] - after[0][1]
    assert STALL_AFTER_S <= shift <= STALL_AFTER_S + 0.5
    assert all(g - w == pytest.approx(shift, abs=1e-6) for g, w in after)
    by_id = {p['id']: p for p in faulty.results['packages']}
    assert [by_id[i]['dropped_off'] for i in (1, 2)] == pytest.approx([29.2, 101.4])
    assert [by_id[i]['dropped_off'] for i in (3, 4)] == pytest.approx(
        [199.5 + shift, 294.0 + shift])

