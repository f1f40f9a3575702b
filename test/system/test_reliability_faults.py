"""Faults: APDS nodes crash mid-delivery and come back; the run completes, no package lost,
none delivered twice (docs/reliability.md).

A crash in one process is ``ApdsSystem.kill``: the node is taken out of the executor and
destroyed, with no transition and no goodbye. The lifecycle manager's heartbeat finds it
lost, its respawn hook makes a fresh node of that kind, and the manager configures it, loads
the last checkpoint the old one published and activates it. Every run is audited at every
step by a lockstep participant (apds_ros2/tools/soak.py): requested = delivered + waiting + on
the AGV.

The runs with crashes go through ``apds_ros2/tools/soak.py`` in a child process, because a node made
late in a run needs Fast DDS's intraprocess delivery off (``enable_late_joiners``), which only
a process that has not yet created a DDS participant can choose. Crash times come from the
fault-free run, which lockstep makes identical to the offline composition."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from apds_ros2 import constants as c
from apds_ros2.system.bringup import ApdsSystem, RunOptions
from apds_ros2.system.offline import OfflineOptions, run_offline

ROOT = Path(__file__).resolve().parents[2]

# Four packages; fault-free: picked up at 1.1, 70.0, 131.1, 272.5 s, dropped off at 29.2,
# 101.4, 196.8, 310.0 s (FCFS). The DS says "available" at 69.7 s, the SS selects package 2
# at 69.8 s, the DS takes it at 69.9 s.
FOUR = {'name': 'four', 'algorithm': 'FCFS', 'end': {'max_time': 1500},
        'requests': [{'at': 1, 'delivery_time': 2, 'house': 2, 'deadline': 300},
                     {'at': 2, 'delivery_time': 2, 'house': 3, 'deadline': 600},
                     {'at': 3, 'delivery_time': 1, 'house': 1, 'deadline': 900},
                     {'at': 4, 'delivery_time': 1, 'house': 2, 'deadline': 950}]}


def soak(tmp_path: Path, *args: str, scenario: dict | None = None,
         timeout: float = 240.0) -> dict:
    """Run ./apds soak --ros in a child process (same ROS domain); its figures."""
    out = tmp_path / 'figures.json'
    cmd = [sys.executable, '-m', 'apds_ros2.tools.soak', '--ros', '--json', str(out),
           '--out', str(tmp_path), *args]
    if scenario is not None:
        path = tmp_path / 'scenario.json'
        path.write_text(json.dumps(scenario))
        cmd += ['--scenario', str(path)]
    env = {k: v for k, v in os.environ.items() if k != 'FASTRTPS_DEFAULT_PROFILES_FILE'}
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f'soak failed:\n{proc.stderr[-4000:]}'
    return json.loads(out.read_text())


def assert_exactly_once(figures: dict, packages: int) -> None:
    assert figures['requested'] == figures['delivered'] == packages
    assert figures['lost'] == 0 and figures['duplicates'] == 0
    assert figures['steps_audited'] >= figures['steps'] - 2, 'audited at every step'


@pytest.mark.unit
def test_the_fault_free_run_is_the_offline_one():
    """The crash times below are read off this run."""
    r = run_offline(OfflineOptions(scenario=FOUR))
    times = [t for p in r['packages'] for t in (p['picked_up'], p['dropped_off'])]
    assert times == pytest.approx([1.1, 29.2, 70.0, 101.4, 131.1, 199.5, 261.0, 294.0])


@pytest.mark.system
def test_each_node_crashed_mid_delivery_comes_back(tmp_path):
    """The DS carrying package 1, the AGV driving package 2, the active and the idle SS while
    package 3 is out, the DS again delivering package 4: all come back, all delivered once."""
    kills = '15:ds,85:agv,150:active_ss,165:idle_ss,280:ds'
    f = soak(tmp_path, '--kill', kills, scenario=FOUR)
    assert_exactly_once(f, 4)
    assert [name for _, name in f['kills']] == ['ds', 'agv', 'ss_fcfs', 'ss_edf', 'ds']
    assert sorted(f['recovered']) == sorted(['ds', 'agv', 'ss_fcfs', 'ss_edf', 'ds'])
    assert f['recovery_s_max'] < 5.0, 'the manager brings a node back within seconds'
    assert 0.0 < f['outage_s_max'] < 10.0, 'from the crash to the next step, bounded'
    assert f['lockstep_dropped'] == [], 'back before the lockstep ack timeout'
    # The AGV came back standing, ignored the latched command of its predecessor, and the DS
    # sent it on its way again.
    assert f['history_commands_ignored'] >= 1 and f['commands_reissued'] >= 1


@pytest.mark.system
def test_a_selection_sent_while_the_ds_is_down_is_sent_again(tmp_path):
    """The DS dies right after saying "available": the SS selects package 2 into the void.
    The restarted DS waits at the station; the SS sees it idle with package 2 still queued and
    selects it again."""
    f = soak(tmp_path, '--kill', '69.8:ds', scenario=FOUR)
    assert_exactly_once(f, 4)
    assert f['recovered'] == ['ds'] and f['selections_resent'] >= 1


@pytest.mark.system
def test_availability_said_while_the_ss_is_down_is_not_waited_for(tmp_path):
    """The active SS dies just before the DS's "available" reaches it; the restarted SS loads
    a checkpoint in which the AGV is busy. It learns otherwise from the latched /apds/available
    if that arrives once it is active, else from the DS's status (next test)."""
    f = soak(tmp_path, '--kill', '69.7:active_ss', scenario=FOUR)
    assert_exactly_once(f, 4)
    assert f['recovered'] == [c.SS_FCFS_NODE]


@pytest.mark.unit
def test_a_restored_ss_takes_the_agv_as_available_when_the_ds_waits():
    """The fallback of the test above, in the SS machine: checkpoint says busy, nothing this SS
    dispatched is queued, the DS says it waits at the station: available, after
    resend_after, and not while the DS is away or a dispatched package is still queued.
    (test/scheduler/test_ss_node_recovery.py drives the node over DDS.)"""
    from apds_ros2.package import Package
    from apds_ros2.scheduler.machine import DsView, SchedulerMachine, SsInputs, SsSnapshot
    waits = DsView(phase='at_station', announced=True)
    ss = SchedulerMachine(c.FCFS, resend_after=1.0)
    ss.load(SsSnapshot(pending=(), dispatched_ids=(1,), agv_available=False))
    ss.activated()
    out = ss.react(SsInputs(t=10.0, ds=waits))
    assert not out.assumed_available and not ss.agv_available
    assert not ss.react(SsInputs(t=10.5)).assumed_available       # not yet resend_after
    out = ss.react(SsInputs(t=11.0))
    assert out.assumed_available and ss.agv_available
    one = Package(id=1, house_number=1, location_x=575.0, location_y=265.0,
                  delivery_time=1.0, deadline=9.0, arrival_time=float('nan'))
    ss.load(SsSnapshot(pending=(), dispatched_ids=(1,), agv_available=False))
    out = ss.react(SsInputs(t=12.0, seen=[one]))       # 1 is still queued: a lost selection
    assert not out.assumed_available and out.resent == one
    away = DsView(phase='to_house', package_id=1)
    out = ss.react(SsInputs(t=14.0, ds=away))
    assert not out.assumed_available and out.resent is None


@pytest.mark.system
def test_chaos_soak_a_crash_every_40_s_with_switches_and_button_presses(tmp_path):
    """Random packages; agv, the active SS, the idle SS, ds crash in turn every 40 s; the
    scenario switches FCFS/EDF every 25 s and the Set EDF / Set FIFO buttons are pressed
    every 35 s. (The long form: ./apds soak --ros --packages 60 --kill-every 300.)"""
    f = soak(tmp_path, '--packages', '6', '--gap', '30', '--seed', '3', '--switch-every', '25',
             '--kill-every', '40', '--press-every', '35')
    assert_exactly_once(f, 6)
    assert len(f['kills']) >= 8 and len(f['recovered']) == len(f['kills'])
    assert {name for _, name in f['kills']} == {c.AGV_NODE, c.SS_FCFS_NODE, c.SS_EDF_NODE,
                                                  c.DS_NODE}
    assert f['button_presses'] >= 3 and f['switches_done'] >= 3


# --- in this process: a member that dies and is not brought back -------------------------------
@pytest.mark.system
def test_a_dead_manager_is_dropped_from_the_barrier_and_the_run_goes_on(context, tmp_path):
    """The lifecycle manager crashes (nothing respawns it): the simulator drops it after the
    ack timeout, says so on /ecs/events, and the nodes it brought up deliver everything."""
    path = tmp_path / 'four.yaml'
    path.write_text(yaml.safe_dump(FOUR))
    system = ApdsSystem(RunOptions(scenario=str(path), timeout=120.0, sim_overrides={
        'lockstep_ack_timeout': 1.0}), context)
    timer = None

    def crash() -> None:
        if system.sim.world.time >= 40.0 and system.manager in system.executor.get_nodes():
            system.kill(c.MANAGER_NODE)
    timer = system.sim.create_timer(0.02, crash)
    try:
        results = system.run()
    finally:
        system.sim.destroy_timer(timer)
        system.close()
    assert results['complete'] and results['delivered'] == 4
    ids = sorted(e['package_id'] for e in results['events'] if e['kind'] == 'delivered')
    assert ids == [1, 2, 3, 4]
    dropped = [e for e in results['events'] if e['kind'] == 'lockstep_dropped']
    assert [e['detail'] for e in dropped] == [f'/{c.MANAGER_NODE}']
    assert 'no ack for step' in dropped[0]['reason']
