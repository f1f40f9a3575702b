"""The one composition (apds_ros2/system/composition.py): what is passed in is what runs (a
World subclass sees every step, the soak's audited World included; a controller; a
scheduler), the SS first brought up is the scenario's and that changes nothing, and a copy
runs on as the original would."""

from __future__ import annotations

from typing import Any

import pytest

from apds_ros2 import constants as c
from apds_ros2.agv import controllers
from apds_ros2.ecs.world import World, results_json
from apds_ros2.scheduler.machine import SchedulerMachine
from apds_ros2.system.composition import Composition, OfflineOptions
from apds_ros2.system.offline import run_offline
from apds_ros2.tools import soak

pytestmark = pytest.mark.system

FOUR = {'name': 'four', 'algorithm': c.EDF, 'end': {'all_delivered': True, 'max_time': 3000},
        'requests': [{'at': 0, 'house': 1, 'delivery_time': 2, 'deadline': 300},
                     {'at': 3, 'house': 3, 'delivery_time': 1, 'deadline': 60},
                     {'at': 20, 'house': 2, 'delivery_time': 3, 'deadline': 90},
                     {'at': 40, 'house': 3, 'delivery_time': 1, 'deadline': 400}]}


class CountingWorld(World):
    """A World that counts the steps it is advanced through and the times it saw."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.advanced: list[float] = []

    def advance(self, dt: float, now: float | None = None) -> None:
        super().advance(dt, now)
        self.advanced.append(now)


def test_a_world_passed_in_runs_every_step_and_changes_nothing():
    comp = Composition(OfflineOptions(scenario=FOUR), world=CountingWorld)
    results = comp.run()
    assert isinstance(comp.world, CountingWorld)
    steps = results['steps']          # steps 0..k; the world advances into each of 1..k
    assert len(comp.world.advanced) == steps - 1
    assert comp.world.advanced[-1] == results['end']['time']
    assert results_json(results) == results_json(run_offline(OfflineOptions(scenario=FOUR)))


def test_the_soak_audits_every_step_of_the_composition():
    f = soak.soak_offline(12, seed=3, mean_gap=40.0, switch_every=30.0)
    assert f['requested'] == f['delivered'] == 12 and f['switches_planned'] > 0
    # books(k) after each step k = 0..K, the last (the one that ends the run) included
    assert f['steps_audited'] == f['steps']


def test_a_controller_passed_in_is_the_one_that_drives():
    tracker = controllers.make(controllers.TRACKER)
    passed = Composition(OfflineOptions(scenario=FOUR), controller=tracker).run()
    named = run_offline(OfflineOptions(scenario=FOUR, controller=controllers.TRACKER))
    spec = run_offline(OfflineOptions(scenario=FOUR))
    assert results_json(passed) == results_json(named)
    assert named['makespan'] != spec['makespan']


def test_a_scheduler_passed_in_builds_both_ss():
    built: list[str] = []

    def scheduler(algorithm: str) -> SchedulerMachine:
        built.append(algorithm)
        return SchedulerMachine(algorithm)

    comp = Composition(OfflineOptions(scenario=FOUR), scheduler=scheduler)
    assert sorted(built) == sorted(c.ALGORITHMS)
    assert results_json(comp.run()) == results_json(run_offline(OfflineOptions(scenario=FOUR)))


def test_the_first_ss_is_the_scenarios_and_bringing_up_fcfs_first_is_the_same():
    """The graph used to activate FCFS and then switch to the scenario's algorithm at step 0;
    the composition brings the scenario's SS up directly. The SS cannot select at step 0
    (the DS's availability reaches it at step 1), so the runs are the same, byte for byte."""
    for algorithm in c.ALGORITHMS:
        options = OfflineOptions(scenario=FOUR, algorithm=algorithm)
        direct = Composition(options)
        assert direct.active == algorithm
        via_fcfs = Composition(options)
        via_fcfs.active, via_fcfs.sent_algorithm = c.FCFS, None
        assert results_json(direct.run()) == results_json(via_fcfs.run()), algorithm
        assert not direct.selections or direct.selections[0][0] >= 1


def test_a_copy_runs_on_as_the_original():
    comp = Composition(OfflineOptions(scenario=FOUR))
    for _ in range(300):
        assert comp.step()
    twin = comp.copy()
    assert twin.world is not comp.world and twin.track is comp.track
    assert results_json(twin.run()) == results_json(comp.run())
    assert comp.selections == twin.selections and comp.commands == twin.commands


# --- the judge and the DS's way round on Table 1 -------------------------------------------
@pytest.mark.parametrize('algorithm', c.ALGORITHMS)
def test_table1_under_the_run_clock_ends_lost_and_under_the_state_clock_completes(algorithm):
    from apds_ros2.agv.machine import AgvParams
    lost = Composition(OfflineOptions(algorithm=algorithm,
                                      agv=AgvParams(turn_clock='run'))).run()
    assert lost['end']['reason'] == 'lost' and not lost['complete']
    # The first excursion of the run clock's 153 ft turns: past the 49.4 ft reach at 15.8 s.
    assert lost['lost']['time'] == pytest.approx(15.78)
    assert lost['end']['time'] == pytest.approx(15.8)
    assert abs(lost['lost']['e']) > lost['displacement']['lost_limit'] == pytest.approx(
        49.445, abs=1e-3)
    done = Composition(OfflineOptions(algorithm=algorithm)).run()
    assert done['end']['reason'] == 'all delivered' and done['complete']
    assert done['lost'] is None
    assert done['displacement']['max_abs'] < done['displacement']['lost_limit']


# (direction rule, algorithm) -> (max lateness, makespan, turn-arounds), spec controller:
# docs/scheduling.md's Table 1 under both rules.
TABLE1 = {
    ('expected_time', c.FCFS): (-69.2, 613.8, 9), ('expected_time', c.EDF): (-103.5, 632.2, 7),
    ('shorter_way', c.FCFS): (-69.2, 654.1, 12), ('shorter_way', c.EDF): (-103.5, 635.7, 10),
}


@pytest.mark.parametrize(('rule', 'algorithm'), list(TABLE1))
def test_table1_under_each_direction_rule(rule, algorithm):
    from apds_ros2.delivery.machine import DsParams
    comp = Composition(OfflineOptions(algorithm=algorithm, ds=DsParams(direction_rule=rule)))
    r = comp.run()
    assert r['complete']
    assert (round(r['max_lateness'], 1), round(r['makespan'], 1), r['turn_arounds']) == \
        TABLE1[(rule, algorithm)]
    # The judge's count (half turns in place) is the DS's turn_around commands.
    assert sum(action == 'turn_around' for _, action, _, _ in comp.commands) == \
        r['turn_arounds']
