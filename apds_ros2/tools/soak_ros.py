"""The soak over the real ROS graph (one process, lockstep, EventsExecutor): an auditor node
takes part in the lockstep barrier and balances the books (``soak_books.Audit``) at every
step, and injects the faults asked for.

At its step k the auditor has been handed everything the simulator published up to tick k
(/ecs/events, /request), and the world cannot have moved on: the simulator applies its gated
inputs (/pickup, /delivered, the velocities) only once every member, the auditor included,
has acked step k. So the world the simulator node runs (``EcsSimNode.world``, public, in this
process) holds exactly the state of tick k, and the auditor checks the books against the queue
published on /request, against the queue the world holds, and against the package the world
has on the AGV. The SS in force at step k is the one SS node that is active (read when no
switch or recovery is under way), so the switches counted are those carried out.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.ecs import world as w
from apds_ros2.tools.soak_books import Audit, AuditError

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

    @property
    def any(self) -> bool:
        return bool(self.kills or self.kill_every or self.press_every)


def audit_tick(audit: Audit, step: int, published: set[int], world: w.World) -> None:
    """Step ``step``'s audit over ROS: the books against the queue published on /request, the
    queue the world holds and the package it has on the AGV (AuditError if any is off)."""
    held = {p.id for p in world.queue}
    if held != published:
        raise AuditError(f'step {step}: /request {sorted(published - held)[:10]} not in the '
                         f'world\'s queue, {sorted(held - published)[:10]} not on /request')
    audit.check(step, held, world.carried)


def ss_in_force(system: Any) -> str | None:
    """The algorithm whose SS node alone is active, or None while that cannot be told (a
    switch or a recovery under way)."""
    if system.manager.busy:
        return None
    active = [alg for alg, name in c.SS_NODE_FOR.items() if system.node(name).active]
    return active[0] if len(active) == 1 else None


def make_auditor(system: Any, faults: Faults) -> Any:
    """A lockstep participant that audits the books at every tick and injects ``faults``."""
    from rclpy.node import Node
    from rclpy.task import Future
    from std_srvs.srv import Trigger

    from apds_interfaces.msg import PackageQueue, SimEvent
    from apds_ros2.lockstep.participant import LockstepParticipant

    class Auditor(Node):
        def __init__(self) -> None:
            super().__init__(AUDITOR, context=system.context)
            self.audit = Audit()
            self.error: str | None = None
            self.queue: set[int] = set()
            self.final = Future()                 # done once the last step is audited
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

        def on_queue(self, msg: PackageQueue) -> None:
            self.queue = {int(p.id) for p in msg.packages}

        def step(self, k: int, t: float) -> None:
            if self.error is None:
                try:
                    audit_tick(self.audit, k, self.queue, system.sim.world)
                    self.audit.note_in_force(k, ss_in_force(system))
                except AuditError as exc:
                    self.error = f'{t:.1f} s: {exc}'
            if (self._killed_at is not None
                    and len(system.manager.recoveries) >= len(self.kills)):
                self.outages.append(time.monotonic() - self._killed_at)
                self._killed_at = None
            if system.sim.finished:
                if not self.final.done():
                    self.final.set_result(k)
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


FINAL_TICK_WAIT_S = 10.0   # wall s to wait for the auditor's audit of the last step


def run_ros(scenario: dict[str, Any], faults: Faults | None = None, timeout: float = 1800.0,
            heartbeat: float = 0.2, context: Any = None,
            sim_overrides: dict[str, Any] | None = None,
            controller: str = 'spec') -> dict[str, Any]:
    """One audited run of ``scenario`` over the real ROS graph with ``faults`` injected: the
    books' figures, the fault figures and the simulator's ``results`` (AuditError if the books
    do not balance). Crashes late in a run need
    ``apds_ros2.system.bringup.enable_late_joiners()`` called first (``main`` does)."""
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
        t0, cpu0 = time.monotonic(), time.process_time()
        try:
            results = system.run()
            if not auditor.final.done():                     # the last tick's audit
                system.executor.spin_until_future_complete(auditor.final, FINAL_TICK_WAIT_S)
            wall, cpu = time.monotonic() - t0, time.process_time() - cpu0
            if auditor.error is not None:
                raise AuditError(auditor.error)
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
                'switches_done': system.manager.switches,
                'button_presses': auditor.presses,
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
    return {'audit': auditor.audit, 'results': results, 'wall_s': wall, 'cpu_s': cpu, **extra}
