"""The SS machine for a fleet: one scheduling service, N delivery services (docs/fleet.md,
"Dispatch").

FCFS and EDF generalised to parallel vehicles, non-preemptive per vehicle: the policy's
heap orders the waiting packages exactly as for one AGV; what is new is *which* vehicle takes
the next one. The rule: **the vehicle free longest** (free = its DS said "available" at the
station), ties within one reaction broken by vehicle number. Under the one-way traffic rule
(fleet/traffic.py) vehicles reach the station in the order they queue there, so the vehicle
free longest is the one at the head of the station's queue: the only one that can leave.
Giving the package to another would leave a vehicle with work waiting behind an idle one,
which is how a fleet deadlocks; so the "nearest free vehicle" is this rule (the head of the
queue is the nearest to the road out), and it is the only choice offered.

Every free vehicle gets a package in the same reaction when enough wait. Recovery is the one
vehicle's (scheduler/machine.py) per vehicle: a package dispatched to vehicle v that v's DS,
idle at the station, never took is sent again *to v* (never to another: a vehicle cut off may
still have it on board), and v is taken as free if its DS says it waits there announced while
this SS thinks it busy. Pure, like the one-vehicle machine it extends.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from apds_ros2.package import Package, package_problem
from apds_ros2.scheduler.machine import DsView, SchedulerMachine, SsInputs, SsOutputs, SsSnapshot


@dataclass
class FleetSchedulerMachine(SchedulerMachine):
    """The SS machine of ``vehicles`` vehicles under one policy."""

    vehicles: int = 2
    free: list[int] = field(default_factory=list)          # free vehicles, first free first
    dispatched_to: dict[int, int] = field(default_factory=dict)   # package id -> vehicle
    views: dict[int, DsView] = field(default_factory=dict)        # vehicle -> DS status

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (isinstance(self.vehicles, int) and self.vehicles >= 1):
            raise ValueError(f'vehicles must be an integer >= 1, got {self.vehicles!r}')

    def _known(self, vehicle: int) -> bool:
        return isinstance(vehicle, int) and 1 <= vehicle <= self.vehicles

    def observe(self, inp: SsInputs) -> tuple[list[Package], list[int]]:
        arrived, withdrawn = self._observe(inp.t, inp.queue, None, None)
        self._free_up(inp.fleet_available, skip=0)
        return arrived, withdrawn

    def react(self, inp: SsInputs) -> SsOutputs:
        t = inp.t
        for v, view in inp.fleet_ds:
            if self._known(v):
                self.views[v] = view
        share = inp.seen is not None and inp.seen is inp.queue and self.paired
        seen = None if inp.seen is None else self._see(inp.seen)
        if self.active_since is None:
            self.active_since = t
        lost = self._lost_selection_of_fleet(t)
        heard = {v: ok for v, ok in inp.fleet_available if self._known(v)}
        assumed = () if lost is not None else self._assumed_free(t, heard)
        for v in assumed:
            heard[v] = True
        if lost is None and inp.queue is None and not heard and not (self.free and self.pending):
            return SsOutputs(pending=self.pending, mode=self.mode, reacted=False)
        arrived, withdrawn = self._observe(t, inp.queue, None, seen if share else None)
        if inp.queue is not None and inp.queue is inp.seen:
            self.paired = True
        self._free_up(sorted(heard.items()), skip=0 if lost is None else lost[0])
        selections = []
        while self.free and self.pending:
            v = self.free.pop(0)
            p = self.order.pop()
            self._dispatch(p.id)
            self.dispatched_to[p.id] = v
            self.sent_at[p.id] = t
            selections.append((v, p))
        if lost is not None:
            self.sent_at[lost[1].id] = t
        self.agv_available = bool(self.free)
        first = selections[0] if selections else (0, None)
        return SsOutputs(selected=first[1], arrived=tuple(arrived), withdrawn=tuple(withdrawn),
                         pending=self.pending, mode=self.mode,
                         resent=None if lost is None else lost[1],
                         resent_to=0 if lost is None else lost[0],
                         assumed_available=bool(assumed), selections=tuple(selections))

    def _free_up(self, heard: Iterable[tuple[int, bool]], skip: int) -> None:
        """Vehicles that said they are free join the end of the line (in vehicle order within
        one reaction); those that said they are busy leave it. ``skip``: a vehicle just sent
        its lost package again is busy whatever it said."""
        for v, ok in heard:
            if ok and v != skip and v not in self.free:
                self.free.append(v)
            elif (not ok or v == skip) and v in self.free:
                self.free.remove(v)

    # --- recovery, per vehicle -------------------------------------------------------------
    def _lost_selection_of_fleet(self, t: float) -> tuple[int, Package] | None:
        """(vehicle, package) for a package dispatched to a vehicle whose DS, idle at the
        station, never took it (the lowest such id), or None."""
        for pid in sorted(self.queued_dispatched):
            v = self.dispatched_to.get(pid)
            view = self.views.get(v) if v is not None else None
            if view is None or not view.idle_at_station:
                continue
            if self._waited(self.sent_at.get(pid, self.active_since), t):
                p = next((p for p in self.seen if p.id == pid and package_problem(p) is None),
                         None)
                if p is not None:
                    return v, p
        return None

    def _assumed_free(self, t: float, heard: dict[int, bool]) -> tuple[int, ...]:
        """Vehicles whose DS waits at the station announced, with nothing dispatched to them
        still queued, that this SS thinks busy: their word came while it was down."""
        if not self._waited(self.active_since, t):
            return ()
        out = []
        for v, view in sorted(self.views.items()):
            if v in self.free or v in heard or not view.announced or not view.idle_at_station:
                continue
            if not any(self.dispatched_to.get(pid) == v for pid in self.queued_dispatched):
                out.append(v)
        return tuple(out)

    # --- hand-over ----------------------------------------------------------------------------
    def snapshot(self) -> SsSnapshot:
        ids = tuple(sorted(self.dispatched))
        return SsSnapshot(pending=tuple(self.order), dispatched_ids=ids,
                          agv_available=bool(self.free), free=tuple(self.free),
                          dispatched_vehicles=tuple(self.dispatched_to.get(i, 0) for i in ids))

    def load(self, snap: SsSnapshot) -> None:
        bad = [v for v in snap.free if not self._known(v)]
        if bad or len(set(snap.free)) != len(snap.free):
            raise ValueError(f'free vehicles {list(snap.free)[:5]} are not a line of vehicles '
                             f'1..{self.vehicles}')
        if snap.dispatched_vehicles and len(snap.dispatched_vehicles) != len(
                snap.dispatched_ids):
            raise ValueError('dispatched_vehicles must name one vehicle per dispatched id')
        super().load(snap)
        self.free = list(snap.free)
        self.agv_available = bool(self.free)
        self.dispatched_to = {i: v for i, v in zip(snap.dispatched_ids,
                                                   snap.dispatched_vehicles, strict=True) if v}
