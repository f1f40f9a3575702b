"""The fleet over real DDS, in one process (issue 16): N AGV and DS nodes under /agv<k>, one
SS, the simulator's per-vehicle topics. In lockstep a fleet's run is its composition's, byte
for byte (the algorithm switch's hand-over between the SS nodes included), and a report naming
a vehicle the world does not have is refused, naming it, with nothing else changed."""

from __future__ import annotations

import pytest
from kit.nodes import Driver, Listener
from kit.ros import Spinner, ros_context
from rclpy.parameter import Parameter

from apds_interfaces.msg import DeliveryReport, PickupRequest, SimEvent
from apds_ros2 import constants as c
from apds_ros2.ecs.node import EcsSimNode
from apds_ros2.ecs.results import results_json
from apds_ros2.system.bringup import RunOptions, run_once
from apds_ros2.system.composition import Composition, OfflineOptions

pytestmark = pytest.mark.system


@pytest.mark.parametrize('vehicles, scenario', [(3, 'algorithm_switch')])
def test_a_lockstep_fleet_is_its_composition_byte_for_byte(vehicles, scenario, tmp_path):
    path = tmp_path / 'results.json'
    results = run_once(RunOptions(vehicles=vehicles, scenario=scenario,
                                  results_file=str(path), timeout=300))
    expected = Composition(OfflineOptions(vehicles=vehicles, scenario=scenario)).run()
    assert path.read_text() == results_json(expected)
    assert results['complete'] and results['safety_violations'] == 0 and results['stalls'] == 0
    assert {p['vehicle'] for p in results['packages']} <= set(range(1, vehicles + 1))
    if scenario == 'algorithm_switch':
        assert any(e['kind'] == 'algorithm' for e in results['events'])


def test_an_unknown_vehicle_is_refused_and_nothing_changes(tmp_path):
    with ros_context() as ctx:
        sim = EcsSimNode(context=ctx, parameter_overrides=[
            Parameter('mode', value=c.REALTIME), Parameter('vehicles', value=2),
            Parameter('real_time_factor', value=10.0), Parameter('scenario_file', value='single')])
        listener = Listener(ctx, {c.EVENTS: SimEvent})
        driver = Driver(ctx, {c.PICKUP: PickupRequest, c.DELIVERED: DeliveryReport})
        spinner = Spinner(ctx, [sim, listener, driver]).start()
        try:
            listener.wait_for(lambda g: driver.matched(c.PICKUP) and driver.matched(c.DELIVERED)
                              and sim.world.packages)
            queue_before = [p.id for p in sim.world.queue]
            driver.publish(c.PICKUP, PickupRequest(id=1, vehicle=7))
            driver.publish(c.DELIVERED, DeliveryReport(id=1, vehicle=3))
            refused = listener.wait_for(lambda g: [
                m for m in g[c.EVENTS] if m.kind == SimEvent.KIND_REFUSED][:2] if len(
                [m for m in g[c.EVENTS] if m.kind == SimEvent.KIND_REFUSED]) >= 2 else None)
            reasons = sorted(m.reason for m in refused)
            assert reasons == ['unknown vehicle 3 (vehicles: 1..2)',
                               'unknown vehicle 7 (vehicles: 1..2)']
            assert [p.id for p in sim.world.queue] == queue_before
            assert all(v.carried is None for v in sim.world.vehicles)
        finally:
            spinner.stop()
