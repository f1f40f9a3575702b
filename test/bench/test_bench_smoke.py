"""Every benchmark of ./apds bench (bench.BENCHES) runs its --quick smoke run to the end and
writes a result in the shared schema: the command, the commit, the machine and its load,
figures with values and commands, and every run with the load it saw. No timing is asserted:
the figures depend on the machine; that the benchmark measured something is what counts."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from apds_ros2.tools.bench import BENCH_DIR, BENCHES, ROOT, lock_free_domain

pytestmark = pytest.mark.system


SIDE_BY_SIDE = 2      # quick runs at once, each in a DDS domain of its own (two cores)


@pytest.fixture(scope='module')
def quick_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Any]]:
    """Every benchmark's --quick run, SIDE_BY_SIDE at a time (no timing is asserted, so they
    may share the machine), each with a ROS_DOMAIN_ID claimed for it: name -> (its output
    folder, the finished process)."""
    base = tmp_path_factory.mktemp('quick')
    runs: dict[str, tuple[Path, Any]] = {}

    def one(name: str) -> None:
        domain, lock = lock_free_domain(exclude={int(os.environ.get('ROS_DOMAIN_ID', '0'))})
        try:
            out = base / name
            env = {**os.environ, 'ROS_DOMAIN_ID': str(domain), 'APDS_DOMAIN_ID': str(domain)}
            proc = subprocess.run([sys.executable, str(Path('bench') / BENCHES[name][0]),
                                   '--quick', '--out', str(out)], cwd=ROOT, env=env,
                                  capture_output=True, text=True, timeout=300)
            runs[name] = (out, proc)
        finally:
            lock.close()
    # The ones paced by the wall clock (realtime runs, timed HTTP load) first, each beside
    # one that wants a core.
    paced = [n for n in ('latency', 'live', 'realtime', 'shim') if n in BENCHES]
    busy = [n for n in BENCHES if n not in paced]
    order = [n for pair in zip(paced, busy, strict=False) for n in pair] + busy[len(paced):]
    with ThreadPoolExecutor(SIDE_BY_SIDE) as pool:
        list(pool.map(one, order))
    return runs


@pytest.mark.parametrize('name', list(BENCHES))
def test_quick_run_records_figures(name: str, quick_runs: dict) -> None:
    tmp_path, proc = quick_runs[name]
    assert proc.returncode == 0, f'{name}: exit {proc.returncode}\n{proc.stderr[-3000:]}'
    result = json.loads((tmp_path / f'{name}.json').read_text())
    assert result['name'] == name
    assert result['command'].startswith((f'python bench/{BENCHES[name][0]} --quick',
                                          f'./apds bench {name} --quick'))
    assert len(result['commit']['head'] or '') == 40
    m = result['machine']
    assert m['cores'] >= 1 and m['python'] and m['date']
    assert len(m['load_1_5_15_start']) == len(m['load_1_5_15_end']) == 3
    figures = result['figures']
    assert figures and all(f['command'] and f['figure'] for f in figures)
    assert any(isinstance(f['value'], (int, float)) for f in figures), figures
    runs = result['runs']
    assert runs and all(len(r['load_1min']) == 2 for r in runs)


def test_fleet_quick_run_times_one_process(quick_runs: dict) -> None:
    """The fleet's smoke run: N = 1 and 2 in one process, each with its stepping and its CPU
    (across hosts: test/fleet/test_fleet_hosts.py, not run twice in the suite)."""
    out, proc = quick_runs['fleet']
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((out / 'fleet.json').read_text())
    ran = sorted((r['mode'], r['vehicles']) for r in result['runs'])
    assert ran == [('one process', 1), ('one process', 2)]
    assert 'test_fleet_hosts' in result['hosts']
    assert all(r['stepping'] > 0 and r['cpu'] > 0 and r['complete'] for r in result['runs'])


def test_a_fleet_run_that_records_nothing_fails(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    spec = importlib.util.spec_from_file_location('bench_fleet', BENCH_DIR / 'bench_fleet.py')
    fleet = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fleet)

    def fails(vehicles: int, scenario: str) -> dict:
        raise RuntimeError(f'no run of {vehicles} vehicles')
    monkeypatch.setattr(fleet, 'ensure_domain', lambda: 0)
    monkeypatch.setattr(fleet, 'isolated', fails)
    monkeypatch.setattr(fleet, 'on_hosts', fails)
    with pytest.raises(SystemExit) as stop:
        fleet.main(['--quick', '--out', str(tmp_path / 'out')])
    assert 'recorded 0 runs' in str(stop.value.code)
    assert not (tmp_path / 'out').exists()
