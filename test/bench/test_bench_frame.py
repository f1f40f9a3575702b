"""The benchmark frame's checks (apds_ros2/tools/bench.py): a benchmark that recorded nothing,
or fewer samples than it should, ends with one line and a non-zero exit and writes nothing;
a result without its runs or figures is refused; what a result carries."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from apds_ros2.tools import bench

pytestmark = pytest.mark.unit


def a_result(**changes: object) -> dict:
    result = {'figures': [bench.figure('laps closed', 3, '', './apds bench x')],
              'runs': [bench.measured({'lap_s': 51.0}, 1.0)]}
    result.update(changes)
    return result


@pytest.mark.parametrize(('n', 'minimum'), [(0, 1), (0, 5), (4, 5)])
def test_too_few_samples_end_the_benchmark(n: int, minimum: int) -> None:
    with pytest.raises(SystemExit) as stop:
        bench.require_samples('laps', n, minimum)
    message = str(stop.value.code)
    assert f'recorded {n} laps, {minimum} expected' in message and '\n' not in message


@pytest.mark.parametrize(('n', 'minimum'), [(1, 1), (5, 5), (9, 5)])
def test_enough_samples_pass(n: int, minimum: int) -> None:
    assert bench.require_samples('laps', n, minimum) is None


@pytest.mark.parametrize('changes', [
    {'runs': []}, {'runs': None}, {'figures': []},
    {'runs': [{'lap_s': 51.0}]},                                  # a run without its load
    {'figures': [bench.figure('laps', 3, '', '')]},               # a figure without a command
])
def test_a_result_breaking_the_schema_is_not_written(changes: dict, tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as stop:
        bench.write_result(tmp_path, 'x', a_result(**changes), '## x\n')
    assert 'result not written' in str(stop.value.code)
    assert not list(tmp_path.iterdir())


def test_a_result_carries_command_commit_and_machine(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, 'argv', [str(bench.BENCH_DIR / 'bench_x.py'), '--quick'])
    bench.write_result(tmp_path, 'x', a_result(), '## x\n')
    result = json.loads((tmp_path / 'x.json').read_text())
    assert result['command'] == 'python bench/bench_x.py --quick'
    assert len(result['commit']['head']) == 40 and isinstance(result['commit']['dirty'], bool)
    m = result['machine']
    assert m['cores'] == bench.os.cpu_count() and m['rmw'] and m['date'].endswith('UTC')
    assert result['runs'][0]['load_1min'][0] == 1.0
    assert result['markdown'] == '## x\n' == (tmp_path / 'x.md').read_text()


def test_figure_keeps_its_table_and_load() -> None:
    f = bench.figure('p99', 4.2, 'ms', './apds bench latency', readme='performance',
                     load=[5.123, 4.0, 4.5])
    assert f['readme'] == 'performance' and f['load'] == [4.0, 5.12]
    assert 'readme' not in bench.figure('p99', 4.2, 'ms', './apds bench latency')


def test_every_bench_script_exists() -> None:
    for script, _ in bench.BENCHES.values():
        assert (bench.BENCH_DIR / script).is_file(), script
