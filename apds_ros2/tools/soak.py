"""Soak the APDS with random packages and audit the package books at every step.

Each package requested must end up delivered exactly once. At every step of the run the
audit checks, from the simulator's own decisions (its events) against what it holds (the
queue, the load):

    requested = delivered + waiting in the queue + on the AGV

and that the queue is exactly the packages requested and not delivered, that the AGV holds
at most one package, picked up and not yet delivered, and that no package is delivered twice.
At the end every package is delivered, once.

    ./apds soak --packages 1000                 # offline (the pure composition)
    ./apds soak --ros --packages 60             # the real ROS graph, lockstep
    ./apds soak --ros --packages 60 --kill-every 300 --switch-every 50

Offline, the soak runs the pure composition (``apds_ros2.system.composition``, what
``run_offline`` runs: the same World and machines the nodes run, wired as the lockstep graph)
with an audited World passed in. Over ROS, an auditor node
takes part in the lockstep barrier and audits at every tick what the simulator published up
to it (/ecs/events, /request); ``--kill-every`` crashes an APDS node in turn (agv, the
active SS, the idle SS, ds) every so many simulated seconds, and the lifecycle manager must
bring it back. Exit status 0 when every audit held and every package was delivered once.
"""

from __future__ import annotations

import json
import random
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.agv import controllers
from apds_ros2.ecs import world as w
from apds_ros2.tools.options import (
    at_least,
    command_parser,
    exit_guarded,
    kills,
    non_negative,
    output_file,
    positive,
    scenario_argument,
)

HOUSES = (1, 2, 3)


def make_scenario(packages: int, seed: int = 1, mean_gap: float = 60.0,
                  switch_every: float = 0.0, name: str = 'soak') -> dict[str, Any]:
    """A scenario of ``packages`` random requests: Poisson arrivals every ``mean_gap`` s on
    average, a random house, delivery_time 0..6 s, a deadline 50..2000 s after arrival; and,
    with ``switch_every``, an FCFS/EDF switch that often until the last arrival."""
    rng = random.Random(seed)
    t, requests = 1.0, []
    for _ in range(packages):
        t += rng.expovariate(1.0 / mean_gap)
        at = round(t, 1)
        requests.append({'at': at, 'house': rng.choice(HOUSES),
                         'delivery_time': rng.randint(0, 6),
                         'deadline': round(at + rng.randint(50, 2000), 1)})
    switches = []
    if switch_every > 0:
        k, at = 0, switch_every
        while at < t:
            switches.append({'at': round(at, 1), 'algorithm': c.EDF if k % 2 == 0 else c.FCFS})
            k, at = k + 1, at + switch_every
    # Generous: the spec's AGV needs ~90 s a package at worst; the run ends when all are in.
    return {'name': name, 'algorithm': c.FCFS, 'requests': requests, 'switches': switches,
            'end': {'all_delivered': True, 'max_time': round(t + 200.0 * packages + 1000.0)}}


class AuditError(AssertionError):
    """The package books do not balance."""


@dataclass
class Audit:
    """The books of one run, kept from the simulator's decisions; ``check`` balances them."""

    arrived: set[int] = field(default_factory=set)
    picked: set[int] = field(default_factory=set)
    delivered: set[int] = field(default_factory=set)
    duplicates: list[int] = field(default_factory=list)
    steps: int = 0            # steps audited
    checks: int = 0           # of which something had changed and the books were re-derived

    def take(self, kind: str, package_id: int) -> None:
        """One decision of the simulator (an event kind of apds_ros2.ecs.world)."""
        if kind == w.ARRIVED:
            if package_id in self.arrived:
                raise AuditError(f'package {package_id} arrived twice')
            self.arrived.add(package_id)
        elif kind == w.PICKED_UP:
            if package_id in self.picked:
                raise AuditError(f'package {package_id} picked up twice')
            self.picked.add(package_id)
        elif kind == w.DELIVERED:
            if package_id in self.delivered:
                self.duplicates.append(package_id)
                raise AuditError(f'package {package_id} delivered twice')
            if package_id not in self.picked:
                raise AuditError(f'package {package_id} delivered, never picked up')
            self.delivered.add(package_id)

    def check(self, queue: Iterable[int], carried: int | None) -> None:
        """Balance the books against the queue and the load the simulator reports."""
        self.checks += 1
        queue = set(queue)
        on_agv = self.picked - self.delivered
        waiting = queue - on_agv
        if queue != self.arrived - self.delivered:
            lost = sorted(self.arrived - self.delivered - queue)
            extra = sorted(queue - (self.arrived - self.delivered))
            raise AuditError(f'queue off the books: lost {lost[:10]}, unknown {extra[:10]}')
        if len(self.arrived) != len(self.delivered) + len(waiting) + len(on_agv):
            raise AuditError(f'requested {len(self.arrived)} != delivered {len(self.delivered)}'
                             f' + waiting {len(waiting)} + on the AGV {len(on_agv)}')
        if len(on_agv) > 1 or not on_agv <= queue:
            raise AuditError(f'on the AGV: {sorted(on_agv)} (queue has them: '
                             f'{on_agv <= queue})')
        if carried is not None and on_agv != {carried}:
            raise AuditError(f'the AGV carries {carried}, the books say {sorted(on_agv)}')

    def final(self, expected: int) -> dict[str, Any]:
        """Every package delivered exactly once: the figures, or AuditError."""
        lost = sorted(self.arrived - self.delivered)
        if len(self.arrived) != expected:
            raise AuditError(f'{len(self.arrived)} packages requested of {expected}')
        if lost or self.duplicates:
            raise AuditError(f'lost {lost[:10]} ({len(lost)}), duplicates {self.duplicates}')
        return {'requested': len(self.arrived), 'delivered': len(self.delivered),
                'lost': len(lost), 'duplicates': len(self.duplicates),
                'steps_audited': self.steps, 'audits_with_changes': self.checks}


# --- offline: the pure composition, with an audited world ----------------------------------
class _AuditedWorld(w.World):
    """A World that balances the books after every control step (and after the run)."""

    audit: Audit

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.audit = Audit()
        self._seen_events = 0
        self._seen_version = -1

    def advance(self, dt: float, now: float | None = None) -> None:
        super().advance(dt, now)
        self.books()

    def books(self) -> None:
        a = self.audit
        a.steps += 1
        new = self.events[self._seen_events:]
        self._seen_events = len(self.events)
        for ev in new:
            a.take(ev.kind, ev.package_id)
        if new or self.queue_version != self._seen_version:
            self._seen_version = self.queue_version
            a.check((p.id for p in self.queue), self.carried)


def soak_offline(packages: int, seed: int = 1, mean_gap: float = 60.0,
                 switch_every: float = 0.0, controller: str = 'spec',
                 substeps: int = 1) -> dict[str, Any]:
    """The soak on the pure composition (what ``run_offline`` runs), its World audited.
    ``substeps`` only changes how finely e(t) is judged (the end point of a step does not
    depend on it), so 1 is the default here, for speed."""
    from apds_ros2.system.composition import Composition, OfflineOptions
    scenario = make_scenario(packages, seed, mean_gap, switch_every)
    t0 = time.monotonic()
    comp = Composition(OfflineOptions(scenario=scenario, controller=controller,
                                      substeps=substeps), world=_AuditedWorld)
    results = comp.run()
    world = comp.world
    assert isinstance(world, _AuditedWorld)
    world.books()
    return _summary('offline', world.audit, packages, results, time.monotonic() - t0,
                    len(scenario['switches']))


# --- over ROS: the real graph, an auditor in the lockstep barrier ---------------------------
AUDITOR = 'soak_auditor'
_EVENT_KINDS = {0: w.ARRIVED, 1: w.PICKED_UP, 2: w.DELIVERED}
ROTATION = (c.AGV_NODE, 'active_ss', 'idle_ss', c.DS_NODE)   # --kill-every's victims, in turn


@dataclass
class Faults:
    """What to do to a ROS run: crash nodes at simulated times (``kills``: (t, name), name an
    APDS node or 'active_ss' / 'idle_ss'), or one node in ``ROTATION`` every ``kill_every``
    s; and press the simulator's Set EDF / Set FIFO buttons every ``press_every`` s."""

    kills: list[tuple[float, str]] = field(default_factory=list)
    kill_every: float = 0.0
    press_every: float = 0.0


def make_auditor(system: Any, faults: Faults) -> Any:
    """A lockstep participant that audits the books at every tick and injects ``faults``."""
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    from apds_interfaces.msg import PackageQueue, SimEvent
    from apds_ros2.lockstep.participant import LockstepParticipant

    class Auditor(Node):
        def __init__(self) -> None:
            super().__init__(AUDITOR, context=system.context)
            self.audit = Audit()
            self.error: str | None = None
            self.queue: list[int] = []
            self.changed = True
            self.kills: list[tuple[float, str]] = []
            self.outages: list[float] = []   # wall s from each kill to the next step after
            self._killed_at: float | None = None   # its recovery (the world waits meanwhile)
            self.presses = 0
            self._plan = sorted(faults.kills)
            self._next_kill = faults.kill_every or None
            self._next_press = faults.press_every or None
            self._buttons = [self.create_client(Trigger, name)
                             for name in (c.SET_EDF, c.SET_FCFS)]
            self.gate = LockstepParticipant(self, lockstep=True, on_step=self.step)
            self.gate.subscribe(SimEvent, c.EVENTS, self.on_event)
            self.gate.subscribe(PackageQueue, c.REQUEST, self.on_queue)
            self.gate.join()

        def on_event(self, ev: SimEvent) -> None:
            kind = _EVENT_KINDS.get(ev.kind)
            if kind is not None and self.error is None:
                try:
                    self.audit.take(kind, int(ev.package_id))
                except AuditError as exc:
                    self.error = f'{ev.time:.1f} s: {exc}'
                self.changed = True

        def on_queue(self, msg: PackageQueue) -> None:
            self.queue = [int(p.id) for p in msg.packages]
            self.changed = True

        def step(self, k: int, t: float) -> None:
            self.audit.steps += 1
            if (self._killed_at is not None
                    and len(system.manager.recoveries) >= len(self.kills)):
                self.outages.append(time.monotonic() - self._killed_at)
                self._killed_at = None
            if self.changed and self.error is None:
                self.changed = False
                try:
                    self.audit.check(self.queue, None)
                except AuditError as exc:
                    self.error = f'{t:.1f} s: {exc}'
            if system.sim.finished:
                return
            while self._plan and t >= self._plan[0][0] - 1e-9:
                self.kill(t, self._plan.pop(0)[1], force=True)
            due = self._next_kill is not None and t >= self._next_kill - 1e-9
            if due and self.kill(t, ROTATION[len(self.kills) % len(ROTATION)]):
                self._next_kill += faults.kill_every
            if self._next_press is not None and t >= self._next_press - 1e-9:
                self._next_press += faults.press_every
                self._buttons[self.presses % 2].call_async(Trigger.Request())
                self.presses += 1

        def kill(self, t: float, victim: str, force: bool = False) -> bool:
            active = system.manager.active_ss or c.SS_FCFS_NODE
            idle = c.SS_EDF_NODE if active == c.SS_FCFS_NODE else c.SS_FCFS_NODE
            name = {'active_ss': active, 'idle_ss': idle}.get(victim, victim)
            if not force and (system.manager.busy or system.manager.lost_nodes()):
                return False              # one fault at a time: try again at the next step
            self.kills.append((round(t, 1), name))
            self._killed_at = time.monotonic()
            system.kill(name)
            return True

    return Auditor()


def run_ros(scenario: dict[str, Any], faults: Faults | None = None, timeout: float = 1800.0,
            heartbeat: float = 0.2, context: Any = None,
            sim_overrides: dict[str, Any] | None = None,
            controller: str = 'spec') -> dict[str, Any]:
    """One audited run of ``scenario`` over the real ROS graph (one process, lockstep,
    EventsExecutor), with ``faults`` injected; the figures, or AuditError. Crashes late in a
    run need ``apds_ros2.system.bringup.enable_late_joiners()`` called first (``main`` does)."""
    import tempfile

    import rclpy
    from rclpy.context import Context

    from apds_ros2.ecs.config import DEFAULT_PARTICIPANTS
    from apds_ros2.system.bringup import ApdsSystem, RunOptions
    faults = faults or Faults()
    own = context is None
    if own:
        context = Context()
        rclpy.init(context=context, args=[
            'soak', '--ros-args', '-p', f'{c.MANAGER_NODE}:heartbeat_period:={heartbeat}'])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'soak.yaml'
        path.write_text(json.dumps(scenario))          # JSON is YAML
        system = ApdsSystem(RunOptions(
            scenario=str(path), timeout=timeout, executor='events',
            agv_overrides={'controller': controller},
            sim_overrides={'lockstep_participants': [*DEFAULT_PARTICIPANTS, AUDITOR],
                           **(sim_overrides or {})}), context)
        auditor = make_auditor(system, faults)
        system.executor.add_node(auditor)
        t0 = time.monotonic()
        try:
            results = system.run()
            wall = time.monotonic() - t0
            if auditor.error is not None:
                raise AuditError(auditor.error)
            auditor.audit.check(auditor.queue, None)
            every = [*system.nodes, *system.retired]     # counters of every instance

            def total(attr: str) -> int:
                return sum(getattr(n, attr, 0) for n in every if n is not system.manager)
            recoveries = system.manager.recoveries
            extra = {
                'kills': auditor.kills, 'recoveries': len(recoveries),
                'recovered': [r['node'] for r in recoveries],
                'outage_s_max': round(max(auditor.outages, default=0.0), 3),
                'recovery_s_max': round(max((r['seconds'] for r in recoveries),
                                            default=0.0), 3),
                'switches_done': system.manager.switches, 'button_presses': auditor.presses,
                'lockstep_dropped': [e['detail'] for e in results['events']
                                     if e['kind'] == w.LOCKSTEP_DROPPED],
                'selections_resent': total('resent'),
                'commands_reissued': total('reissued'),
                'history_commands_ignored': total('ignored_history')}
        finally:
            system.executor.remove_node(auditor)
            auditor.destroy_node()
            system.close()
            if own:
                rclpy.shutdown(context=context)
    expected = len(scenario.get('requests', []))
    return {**_summary('ros', auditor.audit, expected, results, wall,
                       len(scenario.get('switches', []))), **extra,
            'results': results}


def soak_ros(packages: int, seed: int = 1, mean_gap: float = 60.0, switch_every: float = 0.0,
             faults: Faults | None = None, timeout: float = 7200.0,
             controller: str = 'spec') -> dict[str, Any]:
    """The soak over the real ROS graph."""
    out = run_ros(make_scenario(packages, seed, mean_gap, switch_every), faults, timeout,
                  controller=controller)
    out.pop('results')
    return out


def _summary(where: str, audit: Audit, packages: int, results: dict[str, Any], wall: float,
             switches: int) -> dict[str, Any]:
    books = audit.final(packages)
    ids = [e['package_id'] for e in results['events'] if e['kind'] == w.DELIVERED]
    if sorted(ids) != sorted(p['id'] for p in results['packages']) or not results['complete']:
        raise AuditError('the results do not show every package delivered exactly once')
    return {'where': where, **books, 'switches': switches, 'steps': results['steps'],
            'sim_time_s': results['time'], 'wall_s': round(wall, 1),
            'makespan_s': results['makespan'], 'max_lateness_s': results['max_lateness'],
            'refusals': results['refusals']}


def main(argv: list[str] | None = None, prog: str = 'python -m apds_ros2.tools.soak') -> int:
    p = command_parser(prog, __doc__.split('\n\n')[0])
    p.add_argument('--packages', type=at_least(1), default=1000)
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--gap', type=positive, default=60.0, help='mean s between arrivals')
    p.add_argument('--switch-every', type=non_negative, default=0.0,
                   help='s between FCFS/EDF switches (0: none)')
    p.add_argument('--ros', action='store_true', help='over the real ROS graph (lockstep)')
    p.add_argument('--scenario', type=scenario_argument, default=None,
                   help='--ros: run this scenario (a shipped one or a JSON or YAML file) '
                        'instead of random packages')
    p.add_argument('--kill', type=kills, default=[],
                   help='--ros: crash nodes at these simulated times, e.g. 30:ds,75:active_ss')
    p.add_argument('--kill-every', type=non_negative, default=0.0,
                   help='--ros: crash agv, the active SS, the idle SS, ds in turn, every so '
                        'many simulated s (0: none)')
    p.add_argument('--press-every', type=non_negative, default=0.0,
                   help='--ros: press Set EDF / Set FIFO (/ecs/set_edf, /ecs/set_fcfs) in turn '
                        'every so many simulated s (0: none)')
    p.add_argument('--controller', default=controllers.SPEC, choices=controllers.NAMES,
                   help='the AGV controller (docs/agv.md)')
    p.add_argument('--json', type=output_file, default='', help='also write the figures here')
    a = p.parse_args(argv)
    if not a.ros and (a.scenario or a.kill or a.kill_every or a.press_every):
        p.error('--scenario, --kill, --kill-every and --press-every need --ros')
    faults = Faults(kills=a.kill, kill_every=a.kill_every, press_every=a.press_every)
    if a.ros and (faults.kills or faults.kill_every):
        from apds_ros2.system.bringup import enable_late_joiners
        enable_late_joiners()     # before the first DDS participant: respawns late in a run
    try:
        if a.ros and a.scenario:
            import yaml
            out = run_ros(yaml.safe_load(Path(a.scenario).read_text()), faults)
            out.pop('results')
        elif a.ros:
            out = soak_ros(a.packages, a.seed, a.gap, a.switch_every, faults,
                           controller=a.controller)
        else:
            out = soak_offline(a.packages, a.seed, a.gap, a.switch_every, a.controller)
    except AuditError as exc:
        print(f'soak FAILED: {exc}', file=sys.stderr)
        return 1
    text = json.dumps(out, indent=1)
    print(text)
    if a.json:
        Path(a.json).write_text(text + '\n')
    return 0


if __name__ == '__main__':
    exit_guarded(main, 'python -m apds_ros2.tools.soak')
