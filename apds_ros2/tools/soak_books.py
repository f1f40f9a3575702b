"""The soak's package books and its comparison of two runs; pure (no ROS), so that the same
audit runs offline and over ROS, and a test can hand it a broken world.

The books are kept from the simulator's decisions (its events: arrived, picked up,
delivered) and balanced at every step against what the world holds then: the queue (every
package requested and not delivered, the carried one included) and the package on the AGV.

    requested = delivered + waiting in the queue + on the AGV

with the queue exactly the packages requested and not delivered, the AGV carrying exactly the
package picked up and not yet delivered (or nothing), no package arriving, picked up or
delivered twice, and no step left out. The SS in force is noted at every step too, so the
switches counted are those carried out, not those planned.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from apds_ros2.ecs import world as w
from apds_ros2.ecs.results import rounded

# What two runs of one scenario must agree on, per package (PackageRecord's fields).
PACKAGE_FIELDS = ('house', 'arrival', 'deadline', 'picked_up', 'dropped_off', 'lateness',
                  'algorithm')
_TIMES = ('arrival', 'picked_up', 'dropped_off')


class AuditError(AssertionError):
    """The package books do not balance."""


@dataclass
class Audit:
    """The books of one run; ``take`` each decision, ``check`` at every step."""

    arrived: set[int] = field(default_factory=set)
    picked: set[int] = field(default_factory=set)
    delivered: set[int] = field(default_factory=set)
    outstanding: set[int] = field(default_factory=set)   # arrived, not delivered
    on_agv: int | None = None                            # picked up, not delivered
    duplicates: list[int] = field(default_factory=list)
    steps: int = 0                  # steps audited, each with every check
    last_step: int = -1
    in_force: str | None = None     # the SS in force at the last step audited
    switches: list[tuple[int, str]] = field(default_factory=list)   # (first step, algorithm)

    def take(self, kind: str, package_id: int) -> None:
        """One decision of the simulator (an event kind of apds_ros2.ecs.world)."""
        if kind == w.ARRIVED:
            if package_id in self.arrived:
                raise AuditError(f'package {package_id} arrived twice')
            self.arrived.add(package_id)
            self.outstanding.add(package_id)
        elif kind == w.PICKED_UP:
            if package_id in self.picked:
                raise AuditError(f'package {package_id} picked up twice')
            if package_id not in self.outstanding:
                raise AuditError(f'package {package_id} picked up, not in the books\' queue')
            if self.on_agv is not None:
                raise AuditError(f'package {package_id} picked up while {self.on_agv} is on '
                                 f'the AGV')
            self.picked.add(package_id)
            self.on_agv = package_id
        elif kind == w.DELIVERED:
            if package_id in self.delivered:
                self.duplicates.append(package_id)
                raise AuditError(f'package {package_id} delivered twice')
            if package_id != self.on_agv:
                raise AuditError(f'package {package_id} delivered, never picked up'
                                 if package_id not in self.picked else
                                 f'package {package_id} delivered, the AGV carries '
                                 f'{self.on_agv}')
            self.delivered.add(package_id)
            self.outstanding.discard(package_id)
            self.on_agv = None

    def check(self, step: int, queue: Iterable[int], carried: int | None) -> None:
        """Balance the books at ``step`` against the queue and the load the world holds."""
        if step != self.last_step + 1:
            raise AuditError(f'step {step} audited after step {self.last_step}: '
                             f'{step - self.last_step - 1} step(s) not audited')
        self.last_step = step
        self.steps += 1
        held = queue if isinstance(queue, (set, frozenset)) else set(queue)
        if held != self.outstanding:
            lost = sorted(self.outstanding - held)
            extra = sorted(held - self.outstanding)
            raise AuditError(f'step {step}: queue off the books: lost {lost[:10]}, '
                             f'unknown or delivered {extra[:10]}')
        if carried != self.on_agv:
            raise AuditError(f'step {step}: the AGV carries {carried}, the books say '
                             f'{self.on_agv}')
        if carried is not None and carried not in held:
            raise AuditError(f'step {step}: the AGV carries {carried}, not in the queue')
        waiting = len(held) - (carried is not None)
        if len(self.arrived) != len(self.delivered) + waiting + (self.on_agv is not None):
            raise AuditError(f'step {step}: requested {len(self.arrived)} != delivered '
                             f'{len(self.delivered)} + waiting {waiting} + on the AGV '
                             f'{int(self.on_agv is not None)}')

    def note_in_force(self, step: int, algorithm: str | None) -> None:
        """The SS in force at ``step`` (None: none can be told, e.g. mid-switch): a change
        from the last one known is a switch carried out."""
        if algorithm is None:
            return
        if self.in_force is not None and algorithm != self.in_force:
            self.switches.append((step, algorithm))
        self.in_force = algorithm

    def final(self, expected: int, steps: int) -> dict[str, Any]:
        """Every package delivered exactly once and every one of ``steps`` audited: the
        figures, or AuditError."""
        lost = sorted(self.arrived - self.delivered)
        if len(self.arrived) != expected:
            raise AuditError(f'{len(self.arrived)} packages requested of {expected}')
        if lost or self.duplicates:
            raise AuditError(f'lost {lost[:10]} ({len(lost)}), duplicates {self.duplicates}')
        if self.steps != steps:
            raise AuditError(f'{self.steps} of the run\'s {steps} steps audited')
        return {'requested': len(self.arrived), 'delivered': len(self.delivered),
                'lost': len(lost), 'duplicates': len(self.duplicates),
                'steps_audited': self.steps, 'switches_performed': len(self.switches),
                'switch_steps': [list(s) for s in self.switches]}


def first_difference(a: dict[str, Any], b: dict[str, Any], names: tuple[str, str] = (
        'ros', 'offline')) -> str | None:
    """Where two runs of one scenario first differ, in a line (None: they do not). First the
    earliest in simulated time of: a package's record (``PACKAGE_FIELDS``, the first field
    that differs) and a switch carried out (``switch_steps``: step, algorithm); then the
    delivery order, the makespan, the max lateness and the steps. ``a`` and ``b`` are results
    (``World.results`` and more), each with its ``switch_steps``."""
    x, y = rounded(a), rounded(b)
    na, nb = names
    found: list[tuple[float, str]] = []          # (simulated time, what differs there)
    px, py = ({p['id']: p for p in r['packages']} for r in (x, y))
    for pid in sorted(set(px) | set(py)):
        p, q = px.get(pid), py.get(pid)
        if p is None or q is None:
            found.append(((p or q)['arrival'], f'package {pid} only in {nb if p is None else na}'))
            continue
        key = next((k for k in PACKAGE_FIELDS if p[k] != q[k]), None)
        if key is not None:
            times = [v for v in (p[key], q[key]) if isinstance(v, float)] if key in _TIMES else []
            found.append((min(times, default=min(p['arrival'], q['arrival'])),
                          f'package {pid} {key}: {na} {p[key]}, {nb} {q[key]}'))
    step = x.get('step') or 1.0
    sx, sy = x.get('switch_steps', []), y.get('switch_steps', [])
    for i in range(max(len(sx), len(sy))):
        u, v = (sx[i] if i < len(sx) else None), (sy[i] if i < len(sy) else None)
        if u != v:
            found.append((min(s[0] for s in (u, v) if s is not None) * step,
                          f'switch {i + 1} (step, to): {na} {u}, {nb} {v}'))
            break
    if found:
        when, what = min(found)
        return f'at {when:g} s: {what}'
    order = [[e['package_id'] for e in r['events'] if e['kind'] == w.DELIVERED] for r in (x, y)]
    if order[0] != order[1]:
        return f'delivery order: {na} {order[0][:10]}..., {nb} {order[1][:10]}...'
    for key in ('makespan', 'max_lateness', 'steps'):
        if x.get(key) != y.get(key):
            return f'{key}: {na} {x.get(key)}, {nb} {y.get(key)}'
    return None
