"""Every benchmark of ./apds bench (bench.BENCHES) runs its --quick smoke run to the end and
writes a result in the shared schema: the command, the commit, the machine and its load,
figures with values and commands, and every run with the load it saw. No timing is asserted:
the figures depend on the machine; that the benchmark measured something is what counts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from apds_ros2.tools.bench import BENCHES, ROOT

pytestmark = pytest.mark.system


@pytest.mark.parametrize('name', list(BENCHES))
def test_quick_run_records_figures(name: str, tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, str(Path('bench') / BENCHES[name][0]), '--quick',
                           '--out', str(tmp_path)], cwd=ROOT, capture_output=True, text=True,
                          timeout=240)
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
