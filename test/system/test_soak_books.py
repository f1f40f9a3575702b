"""The soak's audit cannot pass on a broken world (apds_ros2/tools/soak_books.py): a package
lost, one delivered twice or back in the queue, the AGV carrying the wrong package, a step
left out, each injected into the books and into the world the audit reads, offline and as
the ROS auditor reads it; and the comparison of two runs finds the first difference."""

from __future__ import annotations

import copy
from types import SimpleNamespace

import pytest

from apds_ros2 import constants as c
from apds_ros2.ecs import world as w
from apds_ros2.tools import soak
from apds_ros2.tools.soak_books import Audit, AuditError, first_difference
from apds_ros2.tools.soak_ros import audit_tick

pytestmark = pytest.mark.unit

# Three packages at once: 2 and 3 wait while 1 rides; a switch to EDF at 50 s.
THREE = {'name': 'three', 'algorithm': c.FCFS,
         'end': {'all_delivered': True, 'max_time': 2000},
         'requests': [{'at': 0.5, 'house': 1, 'delivery_time': 1, 'deadline': 300},
                      {'at': 0.5, 'house': 2, 'delivery_time': 1, 'deadline': 400},
                      {'at': 0.5, 'house': 3, 'delivery_time': 1, 'deadline': 500}],
         'switches': [{'at': 50.0, 'algorithm': c.EDF}]}


def books(arrived=(1, 2), picked=(1,)) -> Audit:
    a = Audit()
    for pid in arrived:
        a.take(w.ARRIVED, pid)
    for pid in picked:
        a.take(w.PICKED_UP, pid)
    return a


def test_books_balance_and_each_fault_is_caught():
    a = books()
    a.check(0, [1, 2], 1)
    with pytest.raises(AuditError, match=r'lost \[2\]'):
        books().check(0, [1], 1)
    with pytest.raises(AuditError, match=r'unknown or delivered \[3\]'):
        books().check(0, [1, 2, 3], 1)
    with pytest.raises(AuditError, match='carries 2, the books say 1'):
        books().check(0, [1, 2], 2)
    with pytest.raises(AuditError, match='carries None, the books say 1'):
        books().check(0, [1, 2], None)
    with pytest.raises(AuditError, match=r'step 2 audited after step 0: 1 step\(s\) not'):
        a.check(2, [1, 2], 1)
    a = books()
    a.take(w.DELIVERED, 1)
    with pytest.raises(AuditError, match='delivered twice'):
        a.take(w.DELIVERED, 1)
    assert a.duplicates == [1]
    with pytest.raises(AuditError, match='never picked up'):
        books().take(w.DELIVERED, 2)
    with pytest.raises(AuditError, match='while 1 is on the AGV'):
        books().take(w.PICKED_UP, 2)
    with pytest.raises(AuditError, match=r'lost \[1, 2\] \(2\)'):
        books().final(2, 0)
    a = Audit()
    a.check(0, [], None)
    with pytest.raises(AuditError, match="1 of the run's 2 steps audited"):
        a.final(0, 2)


class LosingWorld(soak.AuditedWorld):
    """Package 2 vanishes from the world's records at 20 s, without a word."""

    def advance(self, dt: float, now: float | None = None) -> None:
        super().advance(dt, now)
        if self.time >= 20.0 and 2 in self.packages:
            del self.packages[2]


class DoublingWorld(soak.AuditedWorld):
    """Reports package 1's delivery twice."""

    def deliver(self, package_id: int, **kwargs) -> w.Decision:
        d = super().deliver(package_id, **kwargs)
        if d.accepted and package_id == 1:
            self._event(w.DELIVERED, package_id=1)
        return d


class ReturningWorld(soak.AuditedWorld):
    """Package 1, once delivered, is back in the queue a step later."""

    def advance(self, dt: float, now: float | None = None) -> None:
        super().advance(dt, now)
        p = self.packages.get(1)
        if p is not None and p.dropped_off is not None and self.time > p.dropped_off:
            p.dropped_off = None


class MisloadedWorld(soak.AuditedWorld):
    """Says it carries package 3 when package 1 was picked up."""

    def pickup(self, package_id: int, **kwargs) -> w.Decision:
        d = super().pickup(package_id, **kwargs)
        if d.accepted and package_id == 1:
            self.carried = 3
        return d


@pytest.mark.parametrize('world, fault', [
    (LosingWorld, r'queue off the books: lost \[2\]'),
    (DoublingWorld, 'package 1 delivered twice'),
    (ReturningWorld, r'queue off the books: lost \[\], unknown or delivered \[1\]'),
    (MisloadedWorld, 'the AGV carries 3, the books say 1'),
])
def test_the_offline_soak_fails_on_a_broken_world(world, fault):
    with pytest.raises(AuditError, match=fault):
        soak.audit_offline(THREE, world=world)


def test_the_offline_soak_passes_on_the_world_itself_and_counts_the_switch():
    run = soak.audit_offline(THREE)
    f = soak.summary('offline', run, THREE)
    assert f['delivered'] == 3 and f['steps_audited'] == f['steps'] == run['results']['steps']
    assert f['switches_planned'] == f['switches_performed'] == 1
    # the SS in force changes at the step after the one the switch is seen in (50 s)
    assert f['switch_steps'] == [[501, c.EDF]]


def world_of(records: dict[int, bool], carried: int | None) -> SimpleNamespace:
    """What the ROS auditor reads of the simulator's world: its queue and its load."""
    return SimpleNamespace(queue=[SimpleNamespace(id=pid) for pid in records],
                           carried=carried)


def test_the_ros_audit_checks_request_and_the_worlds_queue_and_load():
    audit_tick(books(), 0, {1, 2}, world_of({1: True, 2: True}, 1))
    with pytest.raises(AuditError, match=r'/request \[2\] not in the world\'s queue'):
        audit_tick(books(), 0, {1, 2}, world_of({1: True}, 1))
    with pytest.raises(AuditError, match=r'\[2\] not on /request'):
        audit_tick(books(), 0, {1}, world_of({1: True, 2: True}, 1))
    with pytest.raises(AuditError, match=r'lost \[2\]'):       # both agree, the books do not
        audit_tick(books(), 0, {1}, world_of({1: True}, 1))
    with pytest.raises(AuditError, match='carries 2, the books say 1'):
        audit_tick(books(), 0, {1, 2}, world_of({1: True, 2: True}, 2))


def test_switches_performed_are_changes_of_the_ss_in_force():
    a = Audit()
    for k, alg in enumerate([c.FCFS, c.FCFS, None, c.EDF, None, c.EDF, c.FCFS]):
        a.note_in_force(k, alg)
    assert a.switches == [(3, c.EDF), (6, c.FCFS)]


def test_first_difference_names_where_two_runs_part():
    r = soak.audit_offline(THREE)['results']
    base = {**r, 'switch_steps': [[501, c.EDF]]}
    assert first_difference(base, copy.deepcopy(base)) is None
    one, two = (base['packages'][i] for i in (0, 1))
    later = copy.deepcopy(base)
    later['packages'][1]['picked_up'] += 0.1
    later['packages'][1]['dropped_off'] += 0.1      # and package 1 later still
    later['packages'][0]['dropped_off'] += 5.0
    assert first_difference(later, base) == (
        f'at {one["dropped_off"]:g} s: package 1 dropped_off: ros '
        f'{round(one["dropped_off"] + 5.0, 6)}, offline {one["dropped_off"]}')
    assert one['dropped_off'] < two['picked_up'], 'package 1 differs first in time'
    moved = {**copy.deepcopy(base), 'switch_steps': [[502, c.EDF]]}
    assert first_difference(moved, base) == (
        "at 50.1 s: switch 1 (step, to): ros [502, 'EDF'], offline [501, 'EDF']")
    extra = {**copy.deepcopy(base), 'switch_steps': [[501, c.EDF], [900, c.FCFS]]}
    assert first_difference(extra, base) == (
        "at 90 s: switch 2 (step, to): ros [900, 'FCFS'], offline None")
    swapped = copy.deepcopy(base)
    kinds = [i for i, e in enumerate(swapped['events']) if e['kind'] == w.DELIVERED]
    first, second = (swapped['events'][i] for i in kinds[:2])
    first['package_id'], second['package_id'] = second['package_id'], first['package_id']
    assert first_difference(swapped, base).startswith('delivery order: ros [2, 1, 3]')
    assert first_difference({**base, 'makespan': 1.0}, base).startswith('makespan: ros 1.0')
