"""Two whole lockstep runs at once on this machine, one per ROS domain (the test's and the
project's second domain, ROS_DOMAIN_ID + 100), each in its own process: each gives the results
file of the offline composition for its run, byte for byte, so neither saw the other. Both runs
use the same node and topic names; a single message crossing over would change the barrier's
counts or the packages' records."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest

from apds_ros2 import constants as c
from apds_ros2.ecs.world import results_json
from apds_ros2.system.multiproc import executable, log_times
from apds_ros2.system.offline import OfflineOptions, run_offline

pytestmark = pytest.mark.system

RUN_TIMEOUT_S = 200.0      # wall s for both runs (Table 1 takes ~25 s alone on an idle core)


def start(algorithm: str, domain: int, tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    """One bring-up (simulator and APDS) of Table 1 in its own process and domain."""
    results = tmp_path / f'{algorithm}-{domain}.json'
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    log = (tmp_path / f'{algorithm}-{domain}.log').open('w')
    proc = subprocess.Popen(
        [*executable('apds_bringup', 'apds_ros2.system.bringup'), '--algorithm', algorithm,
         '--results', str(results)], env=env, stdout=log, stderr=subprocess.STDOUT)
    log.close()
    return proc, results


@pytest.mark.timeout(300)
def test_two_runs_in_two_domains_never_see_each_other(tmp_path: Path) -> None:
    domain = int(os.environ['ROS_DOMAIN_ID'])
    plan = {c.FCFS: domain, c.EDF: domain + c.SECOND_DOMAIN_OFFSET}
    runs = {alg: start(alg, d, tmp_path) for alg, d in plan.items()}
    started = time.monotonic()
    expected = {alg: results_json(run_offline(OfflineOptions(algorithm=alg))) for alg in plan}
    assert expected[c.FCFS] != expected[c.EDF]     # a mix-up would show
    try:
        while (any(proc.poll() is None for proc, _ in runs.values())
               and time.monotonic() - started < RUN_TIMEOUT_S):
            time.sleep(0.1)
    finally:
        stuck = [alg for alg, (proc, _) in runs.items() if proc.poll() is None]
        for alg in stuck:
            runs[alg][0].kill()
            runs[alg][0].wait(10)
    logs = {alg: (tmp_path / f'{alg}-{d}.log').read_text()[-2000:] for alg, d in plan.items()}
    assert not stuck, f'{stuck} did not end within {RUN_TIMEOUT_S:g} s: {logs}'
    # They stepped at the same time: from step 0 to the end, by the simulators' own logs.
    spans = {alg: log_times(tmp_path / f'{alg}-{d}.log') for alg, d in plan.items()}
    assert all(set(s) == {'start', 'complete'} for s in spans.values()), logs
    assert max(s['start'] for s in spans.values()) < min(s['complete'] for s in spans.values())
    for alg, (proc, results) in runs.items():
        assert proc.returncode == 0, (alg, logs[alg])
        assert results.read_text() == expected[alg], f'{alg} in domain {plan[alg]}'
