"""Faults under the bridge: the simulator killed mid-run and started again on the same port,
and its HTTP endpoint closed and reopened mid-delivery.

APDS + bridge run in this test's ROS domain d; the simulator (``./apds sim`` as a process of
its own, so it can be killed with SIGKILL) in d + 100.

What "the run resumes" means. A restarted simulator is a fresh world: its clock starts from
0, its queue is its scenario's from the start, its ids are its own (the same numbers again).
The bridge notices (the clock went back across a lost link), logs it and resyncs: the APDS's
clock runs on (``values.SimClock``), the new world's packages reach the APDS under ids it
has not seen (``values.WorldIds``), and nothing about the old world's packages is posted to
the new one. So the APDS drops the old world's packages (the SS sees them leave the queue;
the DS, if it carries one, finishes that leg, its delivery report is not posted and it is
confirmed by the package's absence from the queue, and it returns to the station) and
delivers every package of the new world exactly once. The last world runs to its end: its
results must be complete, every package delivered once, no report refused.

An endpoint that comes back over the same world (the simulator ran on) is not a restart:
the APDS carries on with the same ids and clock and nothing is lost or delivered twice.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest
from kit.apds import apds_with_bridge
from kit.shim_harness import scenario_file, second_domain, sim_endpoint
from kit.waits import free_port
from kit.waits import wait_until as wait
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from apds_ros2 import constants as c
from apds_ros2.bridge.link import CONNECTED, LOST
from apds_ros2.delivery.machine import Phase
from apds_ros2.qos import qos_for
from apds_ros2.system.bringup import ApdsSystem

pytestmark = pytest.mark.system

ROOT = Path(__file__).resolve().parents[2]
RTF = 10.0
BACKOFF = (0.05, 0.4)          # the bridge's back-off here: first delay, longest delay (s)
PARAMS = [Parameter('backoff_initial', value=BACKOFF[0]),
          Parameter('backoff_max', value=BACKOFF[1]),
          Parameter('settle_period', value=0.2), Parameter('poll_period', value=0.003)]
TWO = [{'at': 2, 'delivery_time': 2, 'house': 3, 'deadline': 400},
       {'at': 4, 'delivery_time': 1, 'house': 2, 'deadline': 500}]


class TimeListener(Node):
    """The /time the APDS sees, to show its clock never goes back."""

    def __init__(self, context: Context) -> None:
        super().__init__('bridge_faults_listener', context=context)
        self.times: list[float] = []
        self.create_subscription(Float64, c.TIME, lambda m: self.times.append(m.data),
                                 qos_for(c.TIME))


class SimProcess:
    """``./apds sim`` in a process of its own (domain d + 100), to be killed for real."""

    def __init__(self, port: int, scenario: str, results: Path, log: Path) -> None:
        env = {**os.environ, 'ROS_DOMAIN_ID': str(second_domain())}
        self.results = results
        self._log = log.open('ab')
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'apds_ros2.tools.cli', 'sim', '--port', str(port), '--scenario',
             scenario, '--rtf', str(RTF), '--results', str(results)],
            cwd=ROOT, env=env, stdout=self._log, stderr=subprocess.STDOUT)
        self.url = f'http://127.0.0.1:{port}'

    def up(self) -> bool:
        if self.proc.poll() is not None:
            raise AssertionError(f'the simulator exited with {self.proc.returncode}')
        try:
            with urllib.request.urlopen(self.url + '/', timeout=0.5) as r:
                return r.status == 200
        except OSError:
            return False

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)
        self._log.close()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()
        if not self._log.closed:
            self._log.close()


def ds_phase(system: ApdsSystem) -> tuple[Phase, int]:
    s = system.ds._state
    return s.phase, (s.package.id if s.package else 0)


# Where each kill falls: the DS carrying a package to its house; then just after a drop-off.
KILL_AT = [('carrying', lambda ph, pid, n: ph is Phase.TO_HOUSE and pid),
           ('returning', lambda ph, pid, n: ph is Phase.RETURNING)]
DELIVERING = ('delivering', lambda ph, pid, n: ph is Phase.DELIVERING)
# Six kills (~1 min at load 6): as quick as the first two alone were, so always all six.
SCHEDULE = [*KILL_AT, DELIVERING] * 2


@pytest.mark.timeout(600)
def test_a_killed_simulator_restarted_on_the_same_port_resumes(context, tmp_path):
    scenario = scenario_file(tmp_path / 'two.yaml', TWO, max_time=900.0)
    port = free_port()
    log = tmp_path / 'sim.log'
    started = time.monotonic()
    sim = SimProcess(port, scenario, tmp_path / 'results-0.json', log)
    outages: list[dict[str, Any]] = []
    try:
        listener = TimeListener(context)
        with apds_with_bridge(context, sim.url, PARAMS, extra=[listener]) as (system, bridge):
            wait(lambda: system.manager.active, 30, 'the APDS to come up')
            link = bridge.link
            for n, (where, when) in enumerate(SCHEDULE):
                wait(sim.up, 60, f'simulator {n} to serve')
                wait(lambda n=n: link.state == CONNECTED and link.ids.world == n, 20,
                     f'the bridge in world {n}')
                wait(lambda when=when, n=n: when(*ds_phase(system), n), 90,
                     f'the DS {where} in world {n}')
                phase = ds_phase(system)
                sim.kill()                                    # SIGKILL: no goodbye
                killed = time.monotonic()
                wait(lambda: link.state == LOST, 5, 'the bridge to notice')
                noticed = time.monotonic() - killed
                probes = link.counts['probes']
                time.sleep(1.5)                               # down for a while
                probes = link.counts['probes'] - probes
                sim = SimProcess(port, scenario, tmp_path / f'results-{n + 1}.json', log)
                outages.append({'at': where, 'phase': phase, 'noticed_s': round(noticed, 2),
                                'probes_in_1.5_s': probes})
                # Exponential back-off from BACKOFF[0] to BACKOFF[1]: a few probes, not a loop.
                assert 1 <= probes <= 1.5 / BACKOFF[1] + 6, probes
            wait(sim.up, 60, 'the last simulator to serve')
            wait(lambda: sim.results.is_file(), 150, 'the last world to finish')
            time.sleep(0.5)
            stats = bridge.stats()
            lines = [text for _, _, text in link.history]
            times = list(listener.times)
            delivered_by_ds = system.ds._state.delivered_count
    finally:
        sim.stop()
    results = json.loads(sim.results.read_text())
    kills = len(SCHEDULE)
    print(f'\n{kills} kills survived in {time.monotonic() - started:.0f} s: outages {outages}; '
          f'bridge {stats}; last world: delivered {results["delivered"]}, refusals '
          f'{results["refusals"]}; DS delivered {delivered_by_ds} over all worlds')
    # The last world: every package delivered exactly once, no report refused.
    assert results['complete'] and results['delivered'] == len(TWO)
    assert results['refusals'] == 0
    ids = [pk['id'] for pk in results['packages']]
    assert len(ids) == len(set(ids)) == len(TWO)
    assert all(pk['dropped_off'] is not None for pk in results['packages'])
    # The bridge noticed each loss, reconnected, took each restart for a fresh world.
    # (A loaded machine may time a request out once more: a loss over the same world, which
    # must not be taken for a restart.)
    assert stats['losses'] >= kills and stats['restarts'] == kills == stats['world']
    assert stats['connects'] == stats['losses'] + 1
    kinds = [text.split()[0] for text in lines if not text.startswith('skipped')]
    assert kinds[:2] == ['waiting', 'connected'] or kinds[:1] == ['connected'], lines
    assert kinds.count('lost') == kinds.count('reconnected') == stats['losses'], lines
    assert sum(text.startswith('the simulator at') for text in lines) == kills, lines
    assert stats['stale_posts'] >= 1          # the carried package's report
    # The APDS's clock never went back; nothing of a dead world reached a live one.
    assert all(b > a for a, b in itertools.pairwise(times))
    assert stats['rejected'] == 0 and stats['state'] == CONNECTED


@pytest.mark.timeout(180)
def test_the_endpoint_closed_mid_delivery_and_reopened_loses_nothing(context, tmp_path):
    """The same world comes back (the simulator ran on): no restart, nothing delivered
    twice; the delivery report made while the endpoint was away is posted on return."""
    one = [{'at': 2, 'delivery_time': 8, 'house': 3, 'deadline': 400}]
    scenario = scenario_file(tmp_path / 'one.yaml', one, max_time=600.0)
    port = free_port()
    listener = TimeListener(context)
    with apds_with_bridge(context, f'http://127.0.0.1:{port}', PARAMS,
                          extra=[listener]) as (system, bridge):
        with sim_endpoint(scenario=scenario, rtf=RTF, port=port,
                          domain_id=second_domain()) as ep:
            wait(lambda: system.manager.active, 30, 'the APDS to come up')
            wait(lambda: ds_phase(system)[0] is Phase.DELIVERING, 90, 'the AGV at the house')
            ep.shim.close()                   # the AGV stands at the house: it cannot drift
            wait(lambda: bridge.link.state == LOST, 5, 'the bridge to notice')
            time.sleep(1.0)                   # 10 s of simulation: delivery_time has passed
            ep.shim.reopen()
            assert ep.sim.wait_finished(timeout=90), 'the run did not finish'
            results = ep.sim.results()
            stats = bridge.stats()
        times = list(listener.times)
    assert results['complete'] and results['delivered'] == 1 and results['refusals'] == 0
    assert stats['losses'] == 1 and stats['restarts'] == 0 and stats['world'] == 0
    assert stats['stale_posts'] == 0 and stats['rejected'] == 0
    assert all(b > a for a, b in itertools.pairwise(times))
