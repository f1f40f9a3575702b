"""Faults across processes and what the supervisor learns of them: the SIGKILLs of
``ProcessOptions.kills`` at simulated times, the restart of a managed node's process that ended
(launch's ``respawn``), and, from the lifecycle manager's ManagedNodeEvent messages, when the
manager found each node lost and had it back (``Restart.lost_at`` / ``back_at``).
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.node_support import make_executor
from apds_ros2.system import description as d
from apds_ros2.system.processes import (
    POLL_S,
    SUPERVISOR,
    ProcessOptions,
    ProcessRecord,
    log_path,
)

SUPERVISOR_SETTLE_S = 0.5   # wall s between its barrier topics matching and its JOIN
LOST, BACK = 'lost', 'back'
Mark = tuple[float, str, str]   # (wall time, node, LOST or BACK)


@dataclass
class Restart:
    """A managed node's process that ended mid-run and was started again (``respawn``).
    Wall times are ``time.time()``, the clock of the manager's event stamps."""

    node: str
    old_pid: int
    returncode: int | None
    ended_at: float                    # the supervisor reaped the old process
    killed_at: float | None = None     # it sent the SIGKILL of ``kills``
    kill_sim_time: float | None = None  # the sim time it had heard then
    planned_sim_time: float | None = None
    new_pid: int = 0
    started_at: float | None = None    # the new process was spawned
    lost_at: float | None = None       # the manager found the node lost (its event's stamp)
    back_at: float | None = None       # ... and had it back (active; configured: the idle SS)

    @property
    def since(self) -> float:
        return self.killed_at if self.killed_at is not None else self.ended_at

    @property
    def noticed_s(self) -> float | None:
        """Wall s from the kill (or the death) to the manager finding the node lost."""
        return None if self.lost_at is None else self.lost_at - self.since

    @property
    def recovered_s(self) -> float | None:
        """Wall s from the kill (or the death) to the node active again."""
        return None if self.back_at is None else self.back_at - self.since


def event_mark(msg: Any) -> Mark | None:
    """A ManagedNodeEvent as (stamp in time.time() s, node, LOST or BACK); None for the kinds
    that are neither (answering again after being slow, a respawn that failed)."""
    kind = {msg.KIND_LOST: LOST, msg.KIND_RESPAWNED: BACK}.get(msg.kind)
    if kind is None:
        return None
    return msg.stamp.sec + msg.stamp.nanosec * 1e-9, msg.node, kind


def match_marks(restarts: Sequence[Restart], marks: Sequence[Mark]) -> None:
    """Fill in each restart's lost_at and back_at: the first such marks of its node after it
    died and before its node's next death (each mark serves one restart; a mark missed stays
    None rather than borrowing the next restart's)."""
    used: set[int] = set()

    def first(node: str, kind: str, after: float, before: float) -> float | None:
        for i, (t, n, k) in enumerate(marks):
            if i not in used and n == node and k == kind and after <= t < before:
                used.add(i)
                return t
        return None
    for i, r in enumerate(restarts):
        later = [x.since - POLL_S for x in restarts[i + 1:] if x.node == r.node]
        before = min(later, default=float('inf'))
        r.lost_at = first(r.node, LOST, r.since - POLL_S, before)
        if r.lost_at is not None:
            r.back_at = first(r.node, BACK, r.lost_at, before)


class SupervisorNode:
    """The supervisor's node, in a context of its own: it hears the manager's
    ManagedNodeEvents (``marks``) and, with ``on_time``, the simulator's time, called at each
    step. In lockstep that makes the supervisor a member of the barrier (``SUPERVISOR``, added
    to the simulator's lockstep_participants), so the world waits for ``on_time`` at every
    step: a kill lands on the step it is planned for however starved of CPU the supervisor is
    (heard on /time alone, kills landed up to 1.8 sim s late under a load of 12 on 2 cores).
    In real time it hears /time. ``spin`` stands in for the supervisor's sleep between polls,
    so no thread is needed."""

    def __init__(self, domain_id: int | None = None, lockstep: bool = True,
                 on_time: Callable[[float], None] | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        from rclpy.task import Future

        from apds_interfaces.msg import ManagedNodeEvent
        from apds_ros2.lockstep.participant import LockstepParticipant
        from apds_ros2.qos import qos_for
        self.time = -1.0
        self.marks: list[Mark] = []
        self._hook = on_time
        self._context = Context()
        rclpy.init(args=['multiproc'], context=self._context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self._node = Node(SUPERVISOR, context=self._context)
        self._node.create_subscription(ManagedNodeEvent, c.LIFECYCLE_EVENTS, self._on_event,
                                       qos_for(c.LIFECYCLE_EVENTS))
        self._gate = None
        if on_time is not None:
            self._gate = LockstepParticipant(self._node, lockstep=lockstep,
                                             on_step=self._on_step)
        self._matched_at: float | None = None
        self._executor = make_executor(c.EVENTS_EXECUTOR, self._context)
        self._executor.add_node(self._node)
        self._never = Future()

    def _on_event(self, msg: Any) -> None:
        mark = event_mark(msg)
        if mark is not None:
            self.marks.append(mark)

    def _on_step(self, step: int, t: float) -> None:
        self.time = max(self.time, t)
        if self._hook is not None:
            self._hook(self.time)

    def _try_join(self) -> None:
        """Join once the ticks, the simulator's ack reader and the manager's events are
        matched, and a settle later: a JOIN sent before its reader is matched is lost, and
        step 0 never comes; an event sent before its writer is matched is never heard, and a
        kill early in the run would take a later kill's LOST for its own."""
        node = self._node
        if self._matched_at is None:
            if (node.count_publishers(c.TICK) and node.count_subscribers(c.ACK)
                    and node.count_publishers(c.LIFECYCLE_EVENTS)):
                self._matched_at = time.monotonic()
        elif time.monotonic() - self._matched_at >= SUPERVISOR_SETTLE_S:
            self._gate.join()

    def spin(self, seconds: float) -> None:
        gate = self._gate
        if gate is not None and gate.lockstep and not gate.joined:
            self._try_join()
        self._executor.spin_until_future_complete(self._never, timeout_sec=seconds)

    def close(self) -> None:
        import rclpy
        if self._gate is not None:
            self._gate.close()
        self._executor.shutdown(timeout_sec=1.0)
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)


class Respawner:
    """The supervisor's side of ``respawn`` and ``kills``: which process to SIGKILL when, and
    which ended process to start again when."""

    def __init__(self, o: ProcessOptions, restart_argv: dict[str, list[str]],
                 log_dir: Path) -> None:
        self._o = o
        self._argv = restart_argv
        self._log_dir = log_dir
        self._plan = sorted(o.kills)
        self._killed: dict[str, tuple[float, float, float]] = {}   # node -> wall, sim, plan
        self._count: dict[str, int] = {}
        self._due: list[tuple[float, Restart]] = []
        self.restarts: list[Restart] = []

    def inject(self, live: dict[str, ProcessRecord], now: float) -> None:
        """SIGKILL the processes whose kill time the simulator has reached (``now``, sim s):
        called at each step the supervisor hears, so a kill lands on its step."""
        while self._plan:
            at, node = self._plan[0]
            if now < at - 1e-9 or node not in live:
                return       # not yet, or the node is between processes: wait for it
            self._plan.pop(0)
            record = live[node]
            try:
                os.kill(record.pid, signal.SIGKILL)
            except ProcessLookupError:
                continue     # it died by itself just now: that restart is not ours
            record.ended_by = 'killed'
            self._killed[node] = (time.time(), now, at)

    def ended(self, record: ProcessRecord) -> bool:
        """A process ended mid-run: schedule its restart; False if it is not to restart."""
        node = record.node
        if not (self._o.respawn and node in d.managed_names(d.vehicle_count(self._o))
                and self._count.get(node, 0) < self._o.respawn_limit):
            return False
        self._count[node] = self._count.get(node, 0) + 1
        killed_at, sim_time, planned = self._killed.pop(node, (None, None, None))
        restart = Restart(node=node, old_pid=record.pid, returncode=record.returncode,
                          ended_at=time.time(), killed_at=killed_at, kill_sim_time=sim_time,
                          planned_sim_time=planned)
        self.restarts.append(restart)
        self._due.append((time.monotonic() + self._o.respawn_delay, restart))
        with open(record.log, 'ab') as log:
            log.write(f'--- multiproc: pid {record.pid} ended ({record.ended_by}, rc '
                      f'{record.returncode}); restart {self._count[node]} of '
                      f'{self._o.respawn_limit} ---\n'.encode())
        return True

    def due(self) -> list[tuple[Restart, ProcessRecord]]:
        """The restarts whose delay has passed, each with the record of its new process."""
        now = time.monotonic()
        ready = [r for when, r in self._due if when <= now]
        self._due = [(when, r) for when, r in self._due if when > now]
        return [(r, ProcessRecord(node=r.node, argv=self._argv[r.node],
                                  log=log_path(self._log_dir, r.node),
                                  incarnation=self._count[r.node])) for r in ready]
