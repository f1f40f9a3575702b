"""The ros_shim bridge: the APDS drives a simulator over HTTP with no change to it.

APDS + bridge run in this test's ROS domain d; the simulator + endpoint in domain d + 100
(``harness.second_domain()``), so nothing can loop between them except through HTTP.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from typing import ClassVar

import pytest
from kit import nodes as kit_nodes
from kit.apds import apds_with_bridge
from kit.course_server import CourseServer
from kit.nodes import Driver
from kit.ros import Spinner
from kit.shim_harness import scenario_file, second_domain, sim_endpoint
from kit.waits import free_port
from kit.waits import wait_until as wait
from rclpy.context import Context
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, String

from apds_interfaces.msg import PackageQueue, PickupRequest
from apds_ros2 import constants as c
from apds_ros2.bridge.link import CONNECTED, LOST, WAITING
from apds_ros2.bridge.node import RosShimBridgeNode
from apds_ros2.system.offline import OfflineOptions, run_offline
from apds_ros2.track.geometry import default_track

RTF = 10.0              # reconnect tests: fast, timing does not matter there
DELIVERY_RTF = 5.0      # the delivery test: each wall millisecond of HTTP loop is 5 ms simulated
FAST = [Parameter('backoff_initial', value=0.05), Parameter('backoff_max', value=0.3)]
# The delivery test polls tighter than the course needs (2x real time leaves 50 ms a step)
# and starts sooner: the first package is due 3 s (0.6 s wall) after the simulator starts.
TIGHT = [Parameter('backoff_initial', value=0.02), Parameter('backoff_max', value=0.1),
         Parameter('settle_period', value=0.2), Parameter('poll_period', value=0.002),
         Parameter('drain_period', value=0.001)]


@pytest.fixture
def ctx(context: Context) -> Context:
    """A context in this run's own domain d (the APDS's and the bridge's side)."""
    return context


HEARD = {c.TIME: Float64, c.ANGLE_POSITION: Float64, c.ANGLE_POSITION_SPEC: Float64,
         c.X_POSITION: Float64, c.REQUEST: PackageQueue, c.ALGORITHM: String}


class Listener(kit_nodes.Listener):
    """Records what the bridge publishes."""

    def __init__(self, context: Context) -> None:
        super().__init__(context, HEARD, 'bridge_test_listener')


# --- APDS <-> bridge <-> HTTP <-> endpoint <-> simulator ---------------------------------
SMALL = [{'at': 3, 'delivery_time': 2, 'house': 3, 'deadline': 300},
         {'at': 5, 'delivery_time': 1, 'house': 2, 'deadline': 200}]
# Bridge-vs-direct tolerance on each drop-off time (docs/course-compatibility.md, "Bridge
# vs direct"): the HTTP loop adds 0 to 2 control steps of delay; the spec's AGV machine
# switches turns on e(t) thresholds and every turn restarts its speed ramp 30/(1+e^-(t-5)),
# so a step's delay can add or save a whole turn (seconds) on a leg, and legs add up. An AGV
# that missed a stop would be a lap (~100 s) late: outside it.
def drop_off_tolerance(t_direct: float) -> float:
    return 45.0 + 0.05 * t_direct


def run_through_bridge(ctx: Context, scenario: str, algorithm: str = '',
                       timeout: float = 120.0) -> tuple[dict, dict, dict]:
    """(bridged results, direct results, bridge stats) of one scenario."""
    # The direct ROS 2 path's results: the offline composition equals the lockstep ROS graph
    # number for number (test_e2e), and the realtime direct path equals it on a quiet machine.
    direct = run_offline(OfflineOptions(scenario=scenario, algorithm=algorithm))
    port = free_port()
    with apds_with_bridge(ctx, f'http://127.0.0.1:{port}', TIGHT,
                          algorithm=algorithm) as (system, bridge):
        wait(lambda: bridge.link.state == WAITING, 20, 'the bridge waiting')  # no simulator yet
        assert not system.manager.active   # nor the APDS: the simulator names the SS to activate
        with sim_endpoint(scenario=scenario, rtf=DELIVERY_RTF, port=port,
                          domain_id=second_domain(), sim_params={'algorithm': algorithm},
                          shim_params={'flush_period': 0.001}) as ep:
            wait(lambda: system.manager.active, 20, 'the APDS to come up')
            assert ep.sim.wait_finished(timeout=timeout), 'the run did not finish'
            results = ep.sim.results()
            stats = bridge.stats()
    return results, direct, stats


def check_agreement(results: dict, direct: dict, stats: dict) -> None:
    assert results['complete'] and results['delivered'] == direct['delivered']
    assert results['refusals'] == 0
    assert stats['unparsed'] == {} and stats['rejected'] == 0 and stats['losses'] == 0
    assert stats['frames'] > 0.8 * results['steps'], 'the bridge missed many steps'
    by_id = {p['id']: p for p in results['packages']}
    ref = {p['id']: p for p in direct['packages']}
    order = [p['id'] for p in sorted(results['packages'], key=lambda p: p['picked_up'])]
    assert order == [p['id'] for p in sorted(direct['packages'], key=lambda p: p['picked_up'])]
    houses = default_track().houses
    for pid, p in by_id.items():
        house = houses[p['house']]
        row = min(results['trace'], key=lambda r: abs(r[0] - p['dropped_off']))
        assert math.dist(row[1:3], (house.x, house.y)) <= c.ARRIVAL_RADIUS_FT
        assert abs(p['dropped_off'] - ref[pid]['dropped_off']) <= drop_off_tolerance(
            ref[pid]['dropped_off']), (
            pid, p['dropped_off'], ref[pid]['dropped_off'])
    assert results['displacement']['max_abs'] < c.ARRIVAL_RADIUS_FT
    deltas = [round(by_id[pid]['dropped_off'] - ref[pid]['dropped_off'], 1) for pid in ref]
    print(f'\nbridge vs direct: drop-off deltas {deltas} s; makespan '
          f'{results["makespan"]:.1f} vs {direct["makespan"]:.1f} s; max lateness '
          f'{results["max_lateness"]:.1f} vs {direct["max_lateness"]:.1f} s; max|e| '
          f'{results["displacement"]["max_abs"]:.1f} vs {direct["displacement"]["max_abs"]:.1f}'
          f' ft; frames {stats["frames"]}/{results["steps"]} steps')


@pytest.mark.system
def test_apds_through_the_bridge_delivers_like_the_direct_path(ctx, tmp_path):
    scenario = scenario_file(tmp_path / 'small.yaml', SMALL, max_time=900.0)
    check_agreement(*run_through_bridge(ctx, scenario))


# Table 1 through the bridge, under FCFS and EDF, is graded: ./apds grade runs the APDS
# through the bridge as a course program (cases 4 and 5, at the course's 2x, side by side) and
# test/grade/test_grade_programs.py checks those runs against the direct path as above.


@pytest.mark.system
def test_simulator_in_edf_brings_the_apds_up_in_edf(ctx, tmp_path):
    # The bridge hands over /algorithm (latched) before the first step (settle_period), so the
    # manager activates the EDF SS before the delivery service first reports the AGV available.
    scenario = scenario_file(tmp_path / 'one.yaml', SMALL[:1], algorithm='EDF', max_time=300.0)
    port = free_port()
    with apds_with_bridge(ctx, f'http://127.0.0.1:{port}', TIGHT) as (system, _bridge):
        with sim_endpoint(scenario=scenario, rtf=RTF, port=port,
                          domain_id=second_domain()) as ep:
            wait(lambda: system.manager.active, 20, 'the APDS to come up')
            assert system.manager.algorithm == c.EDF and system.manager.switches == 0
            assert ep.sim.wait_finished(timeout=60), 'the run did not finish'
            results = ep.sim.results()
        assert system.ss_edf.active and not system.ss_fcfs.active
    assert results['complete'] and results['refusals'] == 0
    assert [p['algorithm'] for p in results['packages']] == ['EDF']


# --- not there yet, going away, coming back ----------------------------------------------
@pytest.mark.graph
def test_bridge_waits_loses_and_reconnects(ctx):
    port = free_port()
    bridge = RosShimBridgeNode(context=ctx, url=f'http://127.0.0.1:{port}',
                               parameter_overrides=FAST)
    listener = Listener(ctx)
    spinner = Spinner(ctx, [bridge, listener]).start()
    try:
        time.sleep(0.4)
        assert bridge.link.state == WAITING and listener.values(c.TIME) == []
        with sim_endpoint(rtf=RTF, port=port, domain_id=second_domain()) as ep:
            wait(lambda: bridge.link.state == CONNECTED, 5, 'connected')
            wait(lambda: len(listener.values(c.TIME)) > 10, 5, '/time through the bridge')
            ep.shim.close()                                        # the simulator goes away
            wait(lambda: bridge.link.state == LOST, 5, 'lost')
            time.sleep(0.1)
            n = len(listener.values(c.TIME))
            time.sleep(0.3)
            assert len(listener.values(c.TIME)) == n, 'published while the link was down'
            last = listener.values(c.TIME)[-1]
            ep.shim.reopen()                                       # ... and comes back
            wait(lambda: bridge.link.state == CONNECTED, 5, 'reconnected')
            wait(lambda: len(listener.values(c.TIME)) > n + 10, 5, '/time again')
            assert listener.values(c.TIME)[-1] > last + 0.3       # its clock ran on
            stats = bridge.stats()
            lines = [text for _, _, text in bridge.link.history]
        assert stats['connects'] == 2 and stats['losses'] == 1
        kinds = [text.split()[0] for text in lines]
        assert kinds == ['waiting', 'connected', 'lost', 'reconnected'], lines
    finally:
        spinner.stop()


# --- an older-version simulator, with bad values ------------------------------------------
class FakeCourseSim(CourseServer):
    """A ros_shim simulator of the older kind (plain type names, the spec's /AVGanglePosition
    only, a connection per request) that now and then answers nonsense."""

    TABLE: ClassVar[dict[str, str]] = {
        '/time': 'Float64', '/AGVxPosition': 'Float64', '/AGVyPosition': 'Float64',
        '/AVGanglePosition': 'Float64', '/displacement': 'Float64', '/request': 'List',
        '/algorithm': 'String', '/AGVxVelocity': 'Float64', '/AGVyVelocity': 'Float64',
        '/AGVangularVelocity': 'Float64', '/pickup': 'Dictionary', '/delivered': 'Dictionary'}
    PACKAGE: ClassVar[dict[str, int]] = {'delivery_time': 3, 'deadline': 140, 'locationX': 290,
                                         'locationY': 115, 'houseNumber': 3, 'id': 4}

    def __init__(self) -> None:
        super().__init__(table=self.TABLE, keep_alive=False)
        self.t = 0.0
        self.n = 0
        self.time_polls = 0

    def answer(self, path: str) -> tuple[int, bytes]:
        with self.lock:
            self.n += 1
            n = self.n
            if path == '/time':
                self.time_polls += 1
                k = self.time_polls
                bad = (b'not json', b'{"Wrong": 1}', b'{"Float64": "abc"}', b'[1, 2]')
                if k % 5 == 0:
                    return 200, bad[(k // 5) % len(bad)]
                self.t += 0.1
                return 200, json.dumps({'Float64': round(self.t, 1)}).encode()
        if path == '/':
            return super().answer(path)
        if path == '/AVGanglePosition':
            return 200, b'{"Float64": 1.25}'
        if path in ('/AGVxPosition', '/AGVyPosition', '/displacement'):
            return 200, b'{"Float64": 100}'
        if path == '/request':
            good = [self.PACKAGE]
            return 200, json.dumps({'List': good if n % 3 else [{'id': 'x'}]}).encode()
        if path == '/algorithm':
            return 200, b'{"String": "FIFO"}'
        return 404, b'{"error": "no such topic"}'


class Writer(Driver):
    """Publishes what the APDS would: velocity commands and pickups."""

    def __init__(self, context: Context) -> None:
        super().__init__(context, {c.X_VELOCITY: Float64, c.PICKUP: PickupRequest},
                         'bridge_test_writer')


@pytest.mark.graph
def test_bridge_skips_bad_values_and_speaks_the_older_dialect(ctx):
    fake = FakeCourseSim().start()
    bridge = RosShimBridgeNode(context=ctx, url=f'http://127.0.0.1:{fake.server_port}')
    listener, writer = Listener(ctx), Writer(ctx)
    spinner = Spinner(ctx, [bridge, listener, writer]).start()
    try:
        wait(lambda: len(listener.values(c.TIME)) > 30, 10, '/time through the bridge')
        wait(lambda: bridge.stats()['unparsed'].get(c.REQUEST, 0) > 0, 10, 'a bad queue')
        wait(lambda: listener.got[c.REQUEST] and listener.values(c.ALGORITHM), 5, 'state')
        wait(lambda: writer.matched(c.X_VELOCITY), 5, 'the bridge subscribing')
        writer.publish(c.X_VELOCITY, Float64(data=2.5))
        writer.publish(c.PICKUP, PickupRequest(id=4, time=1.0))
        wait(lambda: len(fake.posts) >= 2, 5, 'posts')
    finally:
        spinner.stop()
        fake.close()
    stats = bridge.stats()
    assert stats['state'] == CONNECTED and stats['losses'] == 0
    assert stats['unparsed'][c.TIME] > 0, stats
    times = listener.values(c.TIME)
    assert all(isinstance(t, float) for t in times)
    assert all(b > a for a, b in itertools.pairwise(times)), 'a bad /time got through'
    assert stats['angle_topic'] == c.ANGLE_POSITION_SPEC
    assert set(listener.values(c.ANGLE_POSITION)) == {1.25}
    assert set(listener.values(c.ANGLE_POSITION_SPEC)) == {1.25}
    assert listener.values(c.ALGORITHM) == ['FCFS']                    # 'FIFO' upstream
    for q in listener.got[c.REQUEST]:
        assert [(p.id, p.house_number, p.location_x) for p in q.packages] == [(4, 3, 290.0)]
        assert all(math.isnan(p.arrival_time) for p in q.packages)
    posts = dict(fake.posts)
    assert posts['/AGVxVelocity'] == {'Float64': '2.5'}                # older type names
    assert json.loads(posts['/pickup']['Dictionary']) == FakeCourseSim.PACKAGE


@pytest.mark.unit
def test_the_bridge_command_takes_the_shared_node_options():
    """./apds bridge's executor, controller, turn clock and algorithm are the ones every
    command running the nodes takes (tools/options.py), with the same defaults and checks."""
    from apds_ros2.tools.bridge import parser
    from apds_ros2.tools.options import CommandLineError, agv_overrides
    args = parser('apds bridge').parse_args([])
    # no --controller: the AGV's own default (the spec's machine; a fleet's: the tracker)
    assert (args.executor, args.controller, args.turn_clock, args.algorithm) == (
        'events', None, 'state', '')
    assert 'controller' not in agv_overrides(args)
    args = parser('apds bridge').parse_args(['--controller', 'tracker', '--turn-clock', 'run',
                                             '--algorithm', c.EDF, '--executor', 'single'])
    assert agv_overrides(args) == {'turn_clock': 'run', 'controller': 'tracker'}
    for bad in (['--controller', 'pid'], ['--turn-clock', 'wall'], ['--executor', 'multi'],
                ['--algorithm', 'SJF']):
        with pytest.raises(CommandLineError, match=bad[0]):
            parser('apds bridge').parse_args(bad)
