"""Shared fixtures (from ``kit``), the DDS isolation guard, and the kinds of test.

Every test carries markers registered in setup.cfg, set per module (``pytestmark``) or per
test where a module mixes kinds:

* ``unit``: pure code, no ROS graph, no process of its own; seconds for all of them
  (``./apds test -m unit``).
* ``graph``: real rclpy nodes over real DDS in the test's process.
* ``system``: whole runs: the bringup, offline runs of a whole workload, subprocesses, several
  processes, a browser.
* ``fuzz``: property tests (hypothesis), every one fixed-seed (kit/fuzz.py). A long pure one
  (thousands of cases) is ``fuzz`` alone, a quick pure one ``unit`` too, one over DDS
  ``graph`` too. APDS_FUZZ_SCALE scales their case counts; APDS_FUZZ_REPORT=file writes the
  cases each ran (bench/bench_fuzz.py).
* ``slow``: a minute or more each (whole grades of course programs, the long fault schedule).

``-m 'not slow'`` leaves the slow ones out, ``-m 'unit or fuzz'`` runs everything pure; CI
(.ci/run) runs everything. A test with no kind, or with two of unit/graph/system, fails the
collection, so no test hides from ``-m``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
from kit import fuzz
from kit.ros import Spinner, ros_context
from rclpy.context import Context

WHERE = ('unit', 'graph', 'system')   # where a test runs: exactly one, or none if pure fuzz
fuzz.load_profile()                   # before the test modules: every property test fixed-seed


def pytest_configure(config: pytest.Config) -> None:
    """APDS_FUZZ_REPORT=file: each property test's cases, as run, written there (kit.fuzz)."""
    if os.environ.get(fuzz.REPORT):
        config.pluginmanager.register(fuzz.CaseCounter(os.environ[fuzz.REPORT]),
                                      'apds_fuzz_cases')


@pytest.fixture(scope='session', autouse=True)
def _isolated_dds() -> None:
    """Refuse to run on the default domain: ./apds test claims one per run."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if 'ROS_DOMAIN_ID' not in os.environ:
        pytest.exit('run the tests through ./apds test (it claims an isolated ROS_DOMAIN_ID)', 2)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Fail the collection if a test has no kind, or two places to run, or is a property test
    without a fixed seed or the fuzz marker."""
    wrong = fuzz.unseeded(items)
    for item in items:
        where = [k for k in WHERE if item.get_closest_marker(k)]
        marked = item.get_closest_marker('fuzz') is not None
        if len(where) > 1 or not (where or marked):
            wrong.append(f'{item.nodeid}: {where + ["fuzz"] * marked or "no kind"}')
    if wrong:
        raise pytest.UsageError('each test needs one of the markers unit, graph, system (and '
                                'fuzz alone for a pure property test), and each property test '
                                'a fixed seed and the fuzz marker:\n  '
                                + '\n  '.join(wrong[:20]))


@pytest.fixture
def context() -> Iterator[Context]:
    """A fresh rclpy context in this run's domain, shut down after the test."""
    with ros_context() as ctx:
        yield ctx


@pytest.fixture
def spinning(context: Context) -> Iterator[Spinner]:
    """The production executor kind spinning on a thread in the test's context; nodes added
    to it are destroyed at teardown, after the thread is joined."""
    with Spinner(context) as spinner:
        yield spinner
