"""The property tests' frame (test/kit/fuzz.py) and bench/bench_fuzz.py: the cases a property
test ran are hypothesis' own count, not its cap; a property test without a fixed seed fails the
collection; docs/reliability.md's table is the committed bench/results/fuzz.json's."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.statistics import collector
from kit import fuzz

ROOT = Path(__file__).resolve().parents[2]
RESULT = ROOT / 'bench' / 'results' / 'fuzz.json'


def bench_fuzz():
    spec = importlib.util.spec_from_file_location('bench_fuzz', ROOT / 'bench' / 'bench_fuzz.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def cases_of(test) -> dict:
    seen: list[dict] = []
    with collector.with_value(seen.append):
        test()
    [stats] = seen
    return fuzz.counted(stats)


@pytest.mark.unit
def test_the_count_is_the_cases_run_not_the_cap():
    """Two booleans are all a boolean strategy has: hypothesis stops there, below its cap."""
    ran = []

    @settings(max_examples=50, derandomize=True, database=None)
    @given(st.booleans())
    def two(b):
        ran.append(b)
    counted = cases_of(two)
    assert counted['cases'] == len(set(ran)) == 2 and counted['failing'] == 0

    @settings(max_examples=30, derandomize=True, database=None)
    @given(st.integers())
    def many(n):
        pass
    assert cases_of(many)['cases'] == 30


@pytest.mark.unit
def test_every_property_test_is_fixed_seed_by_default():
    assert settings.default.derandomize, 'the kit profile is loaded (test/conftest.py)'
    assert settings(max_examples=3).derandomize


@pytest.mark.unit
def test_a_property_test_without_a_fixed_seed_or_marker_is_found():
    def item(derandomize: bool, marked: bool):
        obj = SimpleNamespace(is_hypothesis_test=True, _hypothesis_internal_use_settings=settings(
            derandomize=derandomize, database=None))
        return SimpleNamespace(obj=obj, cls=None, nodeid=f'x.py::t[{derandomize}-{marked}]',
                               get_closest_marker=lambda name: marked or None)
    plain = SimpleNamespace(obj=lambda: None, cls=None, nodeid='x.py::plain',
                            get_closest_marker=lambda name: None)
    assert fuzz.unseeded([item(True, True), plain]) == []
    assert fuzz.unseeded([item(False, True), item(True, False)]) == [
        'x.py::t[False-True]: derandomize is off (not a fixed seed)',
        'x.py::t[True-False]: a property test without the fuzz marker']


@pytest.mark.unit
def test_the_docs_table_is_the_committed_result():
    """docs/reliability.md between its fuzz markers is what bench/bench_fuzz.py renders from
    bench/results/fuzz.json: nobody edits a case count by hand."""
    bf = bench_fuzz()
    doc = json.loads(RESULT.read_text())
    text = (ROOT / 'docs' / 'reliability.md').read_text()
    assert bf.replace_block(text, bf.render(doc)) == text
    assert doc['command'].startswith('python bench/bench_fuzz.py')
    tests = doc['runs'][0]['tests']
    assert tests and all(t['outcome'] == 'passed' for t in tests.values())
    assert all(t['cases'] > 0 for t in tests.values() if t['properties'])
    assert {f.get('readme') for f in doc['figures']} >= {'reliability'}
    assert doc['figures'][0]['value'] == sum(t.get('cases', 0) for t in tests.values())


@pytest.mark.unit
def test_a_run_that_counted_nothing_or_failed_is_refused():
    bf = bench_fuzz()
    assert bf.problems(0, {}) == ['no property test reported its cases']
    assert bf.problems(1, {'t': {'outcome': 'failed', 'properties': 1, 'cases': 3}}) == [
        't: failed', 'pytest exit status 1']
    assert bf.problems(0, {'t': {'outcome': 'passed', 'properties': 1, 'cases': 0}}) == [
        't: ran no case']
    assert bf.problems(0, {'t': {'outcome': 'passed', 'properties': 1, 'cases': 3}}) == []


@pytest.mark.system
def test_the_report_counts_each_property_test_as_it_ran(tmp_path):
    """APDS_FUZZ_REPORT through a real pytest run: a @given test and a stateful one, each at
    its scaled cap (their strategies do not run out), fixed-seed, passed."""
    report = tmp_path / 'cases.json'
    tests = ['test/system/test_fuzz_inputs.py::test_algorithm_values_are_exactly_fcfs_edf_or_fifo',
             'test/ecs/test_fuzz_world.py::test_pickup_and_delivered_with_any_ids_keep_the_books']
    env = {**os.environ, 'APDS_FUZZ_SCALE': '0.002', 'APDS_FUZZ_REPORT': str(report)}
    proc = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                           *tests], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:]
    runs = json.loads(report.read_text())['tests']
    algorithm = runs[tests[0]]
    assert (algorithm['cases'], algorithm['max_examples']) == (20, 20)     # 10,000 x 0.002
    assert algorithm['derandomize'] and algorithm['outcome'] == 'passed'
    [stateful] = [r for t, r in runs.items() if t.startswith(tests[1])]
    assert stateful['cases'] == stateful['max_examples'] == 1            # 250 x 0.002, >= 1


@pytest.mark.system
def test_bench_fuzz_writes_its_result(tmp_path):
    """bench/bench_fuzz.py on one module at a small scale: fuzz.json as the bench frame writes
    it, each property's cases from the statistics, exit 0."""
    out = tmp_path / 'out'
    proc = subprocess.run([sys.executable, 'bench/bench_fuzz.py', '--scale', '0.002', '--out',
                           str(out), 'test/system/test_fuzz_inputs.py'], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    doc = json.loads((out / 'fuzz.json').read_text())
    assert doc['command'] == ('python bench/bench_fuzz.py --scale 0.002 --out '
                              f'{out} test/system/test_fuzz_inputs.py')
    tests = doc['runs'][0]['tests']
    algorithm = tests['test/system/test_fuzz_inputs.py::'
                      'test_algorithm_values_are_exactly_fcfs_edf_or_fifo']
    assert algorithm['cases'] == 20 and doc['runs'][0]['scale'] == 0.002
    assert doc['figures'][0]['value'] == sum(t.get('cases', 0) for t in tests.values())
    assert (out / 'fuzz.md').read_text().startswith('## Property tests: the cases run')
