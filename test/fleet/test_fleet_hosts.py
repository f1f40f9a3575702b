"""Issue 16's hosts: ``./apds fleet --hosts`` puts the simulator, the scheduling services and
the manager, and each vehicle's nodes on a host of their own (network namespaces on one
bridge, DDS discovering across the subnet, docs/hosts.md), one process per node.

Two runs side by side, each its own network: Table 1 with 3 vehicles on 5 hosts, whose
results are the one-process run's byte for byte (the composition's, which the in-process
lockstep run equals: test_fleet_ros.py); and the same with vehicle 2's link cut for 10 s while
it carries a package and vehicle 3's AGV and DS killed mid-delivery and respawned: every
package delivered exactly once, picked up once, by one vehicle, and nothing left behind."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from apds_ros2 import constants as c
from apds_ros2.ecs.results import results_json
from apds_ros2.system.composition import Composition, OfflineOptions
from apds_ros2.system.hosts import namespaces

pytestmark = pytest.mark.system
ROOT = Path(__file__).resolve().parents[2]

if os.geteuid() != 0 or shutil.which('ip') is None:
    pytest.skip('network namespaces need root and iproute2', allow_module_level=True)


def _fleet(out: Path, *extra: str, domain_offset: int = 0) -> subprocess.Popen:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(int(env.get('ROS_DOMAIN_ID', '0')) + domain_offset)
    return subprocess.Popen(
        [sys.executable, '-m', 'apds_ros2.tools.cli', 'fleet', '--hosts', '--vehicles', '3',
         '--results', str(out / 'results.json'), '--summary', str(out / 'summary.json'),
         '--log-dir', str(out / 'logs'), *extra],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.fixture(scope='module')
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    plain, faults = (tmp_path_factory.mktemp(name) for name in ('plain', 'faults'))
    procs = {'plain': _fleet(plain),
             'faults': _fleet(faults, '--cut', 'agv2:4:10', '--ack-timeout', '30',
                              '--kill', '60:agv3/ds,60:agv3/agv', '--respawn',
                              domain_offset=c.SECOND_DOMAIN_OFFSET)}
    outs = {}
    try:
        for name, proc in procs.items():
            outs[name] = proc.communicate(timeout=600)[0]
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
    for name, proc in procs.items():
        assert proc.returncode == 0, f'{name}:\n{outs[name][-3000:]}'
    return {'plain': plain, 'faults': faults}


def test_table1_with_3_vehicles_on_5_hosts_is_the_one_process_run(runs):
    plain = runs['plain']
    summary = json.loads((plain / 'summary.json').read_text())
    assert summary['hosts'] == ['agv1', 'agv2', 'agv3', 'sim', 'ss']
    expected = Composition(OfflineOptions(vehicles=3)).run()
    assert (plain / 'results.json').read_text() == results_json(expected)
    assert summary['delivered'] == summary['requested'] == 8


def test_a_cut_link_and_killed_nodes_lose_nothing_and_deliver_nothing_twice(runs):
    faults = runs['faults']
    summary = json.loads((faults / 'summary.json').read_text())
    r = json.loads((faults / 'results.json').read_text())
    assert r['complete'] and r['end']['reason'] == 'all delivered'
    (cut,) = summary['cuts']
    assert cut['host'] == 'agv2' and cut['restored_s'] - cut['cut_s'] >= 10.0 - 0.1
    f = summary['faults']
    assert (f['kills_injected'], f['kills_survived'], f['lost'], f['duplicates']) == (2, 2, 0, 0)
    delivered = [e['package_id'] for e in r['events'] if e['kind'] == 'delivered']
    picked = [(e['package_id'], e['vehicle']) for e in r['events'] if e['kind'] == 'picked_up']
    assert sorted(delivered) == sorted(p['id'] for p in r['packages'])
    assert len({pid for pid, _ in picked}) == len(picked) == len(r['packages'])
    # the SS never handed a package to another vehicle: each went out once, on the vehicle
    # that delivered it, and no pickup was refused
    by = dict(picked)
    assert all(e['vehicle'] == by[e['package_id']] for e in r['events']
               if e['kind'] == 'delivered')
    assert not [e for e in r['events'] if e['kind'] == 'refused']
    assert r['safety_violations'] == 0 and r['stalls'] == 0


def test_every_host_is_torn_down(runs):
    assert not namespaces()
