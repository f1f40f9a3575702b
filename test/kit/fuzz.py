"""The property tests' frame: how many cases each tries, their fixed seed, and the count of
cases each actually ran.

* ``examples(n)``: a test's cap on cases, ``n`` at APDS_FUZZ_SCALE=1 (the default), scaled
  for a quicker pass (CI runs at a fraction).
* Fixed seeds: the ``apds`` hypothesis profile (loaded by test/conftest.py before any test
  module is imported) makes ``derandomize=True`` every test's default, and ``unseeded`` fails
  the collection of a property test that turns it off or lacks the ``fuzz`` marker, so a run
  at one scale tries the same cases every time and ``-m fuzz`` selects them all.
* ``CaseCounter`` (a pytest plugin, registered when APDS_FUZZ_REPORT names a file): the cases
  each property test ran, from hypothesis' own statistics (not its ``max_examples`` cap: a
  test stops early when its strategies run out of distinct cases), with what the test
  ``note``-d of its own (messages sent over DDS, accepted, refused), written to that file as
  JSON at the end of the session. bench/bench_fuzz.py turns it into bench/results/fuzz.json.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings
from hypothesis.statistics import collector

SCALE = float(os.environ.get('APDS_FUZZ_SCALE', '1'))
REPORT = 'APDS_FUZZ_REPORT'
PROFILE = 'apds'

settings.register_profile(PROFILE, derandomize=True, database=None)

_notes: dict[str, dict[str, Any]] = {}


def examples(n: int) -> int:
    """Cases per property: ``n`` scaled by APDS_FUZZ_SCALE, at least 1."""
    return max(1, round(n * SCALE))


def load_profile() -> None:
    """Every property test fixed-seed by default (before the test modules build settings)."""
    settings.load_profile(PROFILE)


def note(**figures: Any) -> None:
    """Figures of the running property test's own (e.g. messages accepted and refused),
    reported beside its case count."""
    test = os.environ.get('PYTEST_CURRENT_TEST', '').rsplit(' ', 1)[0]
    _notes.setdefault(test, {}).update(figures)


def _settings_of(item: pytest.Item) -> settings | None:
    """A property test's settings (a stateful test's are its TestCase's); None for others."""
    case = getattr(item, 'cls', None)
    if isinstance(getattr(case, 'settings', None), settings):
        return case.settings
    obj = getattr(item, 'obj', None)
    if getattr(obj, 'is_hypothesis_test', False):     # @given, with @settings or without
        return getattr(obj, '_hypothesis_internal_use_settings', settings.default)
    return None


def unseeded(items: list[pytest.Item]) -> list[str]:
    """The property tests among ``items`` that are not fixed-seed or not marked ``fuzz``."""
    wrong = []
    for item in items:
        found = _settings_of(item)
        if found is None:
            continue
        if not found.derandomize:
            wrong.append(f'{item.nodeid}: derandomize is off (not a fixed seed)')
        if item.get_closest_marker('fuzz') is None:
            wrong.append(f'{item.nodeid}: a property test without the fuzz marker')
    return wrong


def counted(stats: dict[str, Any]) -> dict[str, Any]:
    """One run's cases from hypothesis' statistics: every phase's test cases by status."""
    status: Counter[str] = Counter()
    generated = 0
    for key, phase in stats.items():
        if key.endswith('-phase') and isinstance(phase, dict):
            cases = phase.get('test-cases', [])
            status.update(case['status'] for case in cases)
            if key == 'generate-phase':
                generated = len(cases)
    return {'cases': status['valid'], 'generated': generated,
            'invalid': status['invalid'] + status['overrun'], 'failing': status['interesting'],
            'stopped_because': stats.get('stopped-because', '')}


class CaseCounter:
    """The pytest plugin writing each property test's cases to ``path`` (module docstring)."""

    def __init__(self, path: str) -> None:
        self.path = Path(path)
        self.runs: dict[str, dict[str, Any]] = {}
        self.outcomes: dict[str, str] = {}

    @pytest.hookimpl(hookwrapper=True, trylast=True)
    def pytest_runtest_call(self, item: pytest.Item):
        """Inside hypothesis' own wrapper: its statistics callback, then ours."""
        previous = collector.value
        found = _settings_of(item)

        def record(stats: dict[str, Any]) -> None:
            run = counted(stats)
            kept = self.runs.get(item.nodeid)
            if kept is None:     # the first (or only) property the test runs
                kept = self.runs[item.nodeid] = {
                    **run, 'properties': 0, 'scale': SCALE,
                    'max_examples': found.max_examples if found else None,
                    'derandomize': found.derandomize if found else None}
            else:                # a test running several properties: their sum
                for key in ('cases', 'generated', 'invalid', 'failing'):
                    kept[key] += run[key]
            kept['properties'] += 1
            if previous is not None:
                previous(stats)
        with collector.with_value(record):
            yield

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        if report.when == 'call':
            self.outcomes[report.nodeid] = report.outcome

    def pytest_sessionfinish(self, session: pytest.Session) -> None:
        for test, figures in _notes.items():    # a fixed-size test notes without hypothesis
            self.runs.setdefault(test, {'properties': 0, 'scale': SCALE})['noted'] = figures
        for test, run in self.runs.items():
            run['outcome'] = self.outcomes.get(test, 'not run')
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps({'scale': SCALE, 'tests': self.runs}, indent=1,
                                        sort_keys=True) + '\n')
