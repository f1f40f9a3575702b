"""One process per node (apds_ros2/multiproc.py): the same lockstep run gives the same results
file, byte for byte, as the in-process bring-up. A correctness test: nothing here is timed."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml

from apds_ros2 import constants as c
from apds_ros2.bench_cli import lock_free_domain
from apds_ros2.bringup import RunOptions, run_once
from apds_ros2.multiproc import NODES, ProcessOptions, commands, run_processes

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
    assert list(cmds) == [node for node, _, _ in NODES]
    sim = ' '.join(cmds[c.SIM_NODE])
    for part in ('-p mode:=lockstep', f'-p scenario_file:={scenario}', '-p algorithm:=EDF',
                 '-p results_file:=/tmp/r.json', '-p real_time_factor:=2.0', '--params-file'):
        assert part in sim
    assert 'lockstep:=' not in sim
    for node in (c.AGV_NODE, c.SS_FCFS_NODE, c.SS_EDF_NODE, c.DS_NODE, c.MANAGER_NODE):
        args = cmds[node]
        assert args[args.index('--ros-args'):].count('--params-file') == 2
        assert '-p' in args and 'lockstep:=true' in args
    assert 'controller:=tracker' in cmds[c.AGV_NODE]
    assert 'algorithm:=EDF' in cmds[c.MANAGER_NODE]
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
    assert {p.node for p in run.processes} == {node for node, _, _ in NODES}
    for p in run.processes:
        assert p.ended_by in ('sigint', 'sigkill'), (p.node, p.ended_by, p.returncode)
        assert p.maxrss_kib > 0
    assert run.stepping is not None and run.first_step is not None
