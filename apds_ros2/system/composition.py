"""The APDS composed once, with no ROS: the same World and the same three machines, wired with
exactly the links the lockstep graph has, as an object that can be stepped, copied and fed.

The links, per step k (docs/lockstep.md): the ECS publishes the state at t_k; every machine
reacts once to that state and to what the others said at step k-1; what they say at step k
reaches the ECS, and each other, at step k+1. An algorithm switch seen at step k takes effect
between steps k and k+1, the outgoing SS having reacted at k. The SS brought up first is the
scenario's (the ECS's) algorithm, as in the graph.

``run_offline`` (system/offline.py) is ``Composition(...).run()``; the service-time model and
the optimum (apds_ros2/analysis/) step, copy and feed it and give it a fixed-order SS; the
soak (tools/soak.py) gives it an audited World. test/analysis/test_optimal.py and
test/system/test_composition.py check it against the lockstep results.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.agv import controllers
from apds_ros2.agv import machine as agv
from apds_ros2.delivery import machine as ds
from apds_ros2.ecs.fleet_judge import DEFAULT_SAFETY_DISTANCE_FT, DEFAULT_STALL_AFTER_S
from apds_ros2.ecs.scenario import (
    Scenario,
    ScenarioRunner,
    check_against_track,
    find_scenario,
    load_scenario,
    parse_scenario,
    vehicle_poses,
    with_vehicles,
)
from apds_ros2.ecs.world import FROM_SCENARIO, World
from apds_ros2.fleet import traffic
from apds_ros2.fleet.traffic import TrafficParams
from apds_ros2.package import Package
from apds_ros2.scheduler.fleet import FleetSchedulerMachine
from apds_ros2.scheduler.machine import SchedulerMachine, SsInputs
from apds_ros2.track.geometry import Track, default_track, load_track


@dataclass
class OfflineOptions:
    """What a pure run takes; defaults are those of config/apds.yaml and config/ecs_sim.yaml."""

    scenario: str | dict = ''          # a shipped name, a path, a parsed mapping; '' Table 1
    algorithm: str = ''                # '' = the scenario's
    track_file: str = ''
    agv: agv.AgvParams = field(default_factory=agv.AgvParams)
    controller: str = controllers.SPEC  # or 'tracker' (apds_ros2/agv/tracker.py)
    fleet_controller: str = controllers.TRACKER   # a fleet's AGVs' (docs/fleet.md)
    ds: ds.DsParams = field(default_factory=ds.DsParams)
    step: float = c.CONTROL_PERIOD_S
    substeps: int = 10
    request_period: float = 1.0
    off_track_limit: float = 20.0
    lost_limit: float = 0.0            # 0 = derived from the track (ecs/judge.py)
    vehicles: int = 0                  # 0 = the scenario's (1 unless it says; docs/fleet.md)
    traffic: TrafficParams = field(default_factory=TrafficParams)
    safety_distance: float = DEFAULT_SAFETY_DISTANCE_FT
    stall_after: float = DEFAULT_STALL_AFTER_S


@dataclass
class _Car:
    """One vehicle's machines in the composition, and what they said at the last step."""

    agv_state: Any
    ds_state: ds.DsState
    velocity: agv.AgvOutputs | None = None
    pickup: int | None = None
    delivered: int | None = None
    cmd_event: str | None = None
    selection: Package | None = None       # the SS's, delivered to this DS at the next step
    available: bool | None = None


def scenario_of(spec: str | Path | dict | Scenario) -> Scenario:
    """A Scenario from a shipped name, a path, a parsed mapping, a Scenario, or '' for
    Table 1."""
    if isinstance(spec, Scenario):
        return spec
    if isinstance(spec, dict):
        return parse_scenario(spec, source='<offline>', name=str(spec.get('name', 'offline')))
    return load_scenario(find_scenario(spec))      # a shipped name, a file, '' = Table 1


SchedulerFactory = Callable[[str], SchedulerMachine]   # algorithm -> its SS machine


def fleet_scheduler(factory: SchedulerFactory, algorithm: str, vehicles: int
                    ) -> FleetSchedulerMachine:
    """A fleet's SS machine (only the real one: the analysis's fixed-order SS is for one
    vehicle; the fleet's optimum is analysis/fleet_optimum.py)."""
    if factory is not SchedulerMachine:
        raise ValueError('a fleet is scheduled by the fleet SS machine only')
    return FleetSchedulerMachine(algorithm, vehicles=vehicles)
WorldFactory = Callable[..., World]                    # World's signature (a subclass will do)


class Composition:
    """The world, the scenario runner, the two SS machines, the DS's and the AGV's states and
    what each said at the last step; ``step`` runs one step of the links. It records the SS's
    selections, the DS's commands and availability ticks, and (if ``modes`` is a list) the
    AGV's mode per step: the analysis reads legs from them.

    ``scheduler`` builds each algorithm's SS (the analysis passes a fixed-order one);
    ``controller`` is the AGV's (default: ``options.controller`` with ``options.agv``);
    ``world`` builds the World (the soak passes an audited subclass)."""

    def __init__(self, options: OfflineOptions | None = None, track: Track | None = None, *,
                 scheduler: SchedulerFactory = SchedulerMachine,
                 controller: controllers.Controller | None = None,
                 world: WorldFactory = World) -> None:
        o = self.options = options or OfflineOptions()
        self.track = track or (load_track(o.track_file) if o.track_file else default_track())
        self.scenario = with_vehicles(scenario_of(o.scenario), o.vehicles)
        check_against_track(self.scenario, self.track)
        poses = vehicle_poses(self.scenario, self.track, o.traffic, o.safety_distance)
        self.world = world(self.track, algorithm=o.algorithm or self.scenario.algorithm,
                           substeps=o.substeps, off_track_limit=o.off_track_limit,
                           lost_limit=o.lost_limit or None,
                           **({'pose': self.scenario.start} if poses is None else {
                               'poses': poses, 'safety_distance': o.safety_distance,
                               'stall_after': o.stall_after}))
        self.fleet = poses is not None
        self.runner = ScenarioRunner(self.scenario, self.world)
        self.request_every = max(1, round(o.request_period / o.step))
        if self.fleet:
            count = len(poses)
            self.machines = {alg: fleet_scheduler(scheduler, alg, count) for alg in c.ALGORITHMS}
            self.ds_params = replace(o.ds, direction_rule=ds.DirectionRule.ONE_WAY)
        else:
            self.machines = {alg: scheduler(alg) for alg in c.ALGORITHMS}
            self.ds_params = o.ds
        self.active = self.world.algorithm
        self.controller = controller or controllers.make(
            o.fleet_controller if self.fleet else o.controller, o.agv)
        self.cars = [_Car(self.controller.initial_state(), ds.DsState() if not self.fleet else
                          ds.start_state(self.track, v.x, v.y, self.ds_params))
                     for v in self.world.vehicles]
        self.sent_version, self.sent_algorithm = -1, self.world.algorithm
        self.end: dict[str, Any] | None = None
        self.k = 0
        self.inject: list[tuple[int, float, float]] = []   # (house, delivery_time, deadline)
        self.selections: list[tuple[int, int]] = []        # (tick, id)
        self.commands: list[tuple[int, str, int, int]] = []  # (tick, action, direction, id)
        self.available_ticks: list[int] = []               # ticks the DS said available
        self.modes: list[str] | None = None                # AGV mode per tick, if wanted

    # Vehicle 1's machines, as the one-vehicle analysis reads them.
    agv_state = property(lambda self: self.cars[0].agv_state,
                         lambda self, value: setattr(self.cars[0], 'agv_state', value))
    ds_state = property(lambda self: self.cars[0].ds_state,
                        lambda self, value: setattr(self.cars[0], 'ds_state', value))
    velocity = property(lambda self: self.cars[0].velocity)
    pickup = property(lambda self: self.cars[0].pickup)
    delivered = property(lambda self: self.cars[0].delivered)
    cmd_event = property(lambda self: self.cars[0].cmd_event)
    selection = property(lambda self: self.cars[0].selection)
    available = property(lambda self: self.cars[0].available)

    def copy(self) -> Composition:
        """An independent copy (the track, read-only, is shared)."""
        return copy.deepcopy(self, {id(self.track): self.track})

    def forget(self) -> None:
        """Drop the world's trace and events and the records (the model has no use for them,
        and they would make every copy dearer)."""
        self.world.trace.clear()
        self.world.events.clear()
        self.world.drain_events()
        self.selections.clear()
        self.commands.clear()
        self.available_ticks.clear()

    def _apply(self, t: float) -> None:
        """The ECS's half of step k: what the machines said at k-1, the world to t_k, the
        scenario's and the injected requests."""
        w = self.world
        # In the simulator's order (lockstep/coordinator.py releases a step's topics sorted
        # by name, the ECS sorts a fleet's reports by vehicle): velocities, drop-offs, pickups.
        for n, car in enumerate(self.cars, start=1):
            if car.velocity is not None:
                w.set_velocity(car.velocity.x_velocity, car.velocity.y_velocity,
                               car.velocity.angular_velocity, vehicle=n)
        for n, car in enumerate(self.cars, start=1):
            if car.delivered is not None:
                w.deliver(car.delivered, vehicle=n)
        for n, car in enumerate(self.cars, start=1):
            if car.pickup is not None:
                w.pickup(car.pickup, vehicle=n)
        if self.k > 0:
            w.advance(self.options.step, now=t)
        self.runner.apply_due(t)
        for house, delivery_time, deadline in self.inject:
            decision = w.add_request(house, delivery_time, deadline, topic='',
                                     source=FROM_SCENARIO)
            if not decision.accepted:
                raise ValueError(f'the ECS refused an injected request: {decision.reason}')
        self.inject.clear()

    def step(self, max_steps: int | None = None) -> bool:
        """Step k of the links; False once the run has ended (``end`` says why)."""
        o, w, k = self.options, self.world, self.k
        t = k * o.step
        self._apply(t)
        reason = self.runner.ended(t)
        queue = None
        if w.queue_version != self.sent_version or k % self.request_every == 0:
            self.sent_version = w.queue_version
            queue = [p.as_package() for p in w.queue]
        switch_to = None
        if w.algorithm != self.sent_algorithm:
            self.sent_algorithm = switch_to = w.algorithm
        if reason is None and max_steps is not None and k >= max_steps:
            reason = f'max_steps {max_steps}'
        if reason is not None:
            self.end = {'reason': reason, 'time': t}
            return False

        # --- every machine reacts to step k ---------------------------------------------
        held = traffic.holds(self.track, [(v.x, v.y, v.theta, v.s) for v in w.vehicles],
                             o.traffic) if self.fleet else [False]
        for car, v, hold in zip(self.cars, w.vehicles, held, strict=True):
            car.agv_state, car.velocity = self.controller.step(car.agv_state, agv.AgvInputs(
                t=t, x=v.x, y=v.y, theta=v.theta, e=v.e,
                start=car.cmd_event == 'start', stop=car.cmd_event == 'stop',
                turn_around=car.cmd_event == 'turn_around', hold=hold))
        ss = self.machines[self.active]
        if self.fleet:
            ss_out = ss.react(SsInputs(t=t, queue=queue, fleet_available=tuple(
                (n, car.available) for n, car in enumerate(self.cars, start=1)
                if car.available is not None)))
            chosen = dict(ss_out.selections)
        else:
            ss_out = ss.react(SsInputs(t=t, queue=queue, available=self.cars[0].available))
            chosen = {1: ss_out.selected}
        ids = None if queue is None else frozenset(p.id for p in queue)
        outs = []
        for n, (car, v) in enumerate(zip(self.cars, w.vehicles, strict=True), start=1):
            car.ds_state, ds_out = ds.react(car.ds_state, ds.DsInputs(
                t=t, x=v.x, y=v.y, theta=v.theta, selection=car.selection, queue_ids=ids),
                self.track, self.ds_params)
            outs.append(ds_out)
            car.selection = chosen.get(n)
            car.pickup = ds_out.pickup
            car.delivered = None if ds_out.delivered is None else ds_out.delivered[0]
            car.available = ds_out.available
            car.cmd_event = None if ds_out.cmd is None else ds_out.cmd.action.value
        if switch_to is not None and switch_to != self.active:
            self.machines[switch_to].load(ss.snapshot())
            self.active = switch_to
        self._record(ss_out.selected, outs[0])
        self.k += 1
        return True

    def _record(self, selected: Package | None, ds_out: ds.DsOutputs) -> None:
        k = self.k
        if selected is not None:
            self.selections.append((k, selected.id))
        if ds_out.cmd is not None:
            self.commands.append((k, ds_out.cmd.action.value, ds_out.cmd.direction,
                                  ds_out.cmd.package_id))
        if ds_out.available:
            self.available_ticks.append(k)
        if self.modes is not None:
            self.modes.append(self.agv_state.mode.value)

    def run(self, max_steps: int | None = None) -> dict[str, Any]:
        """Step until the scenario ends (or ``max_steps``); the results."""
        while self.step(max_steps):
            pass
        return self.results()

    def results(self) -> dict[str, Any]:
        """What the simulator node's ``results()`` gives for the same run."""
        return {**self.world.results(), 'scenario': self.scenario.name,
                'track': self.track.name, 'mode': 'lockstep', 'step': self.options.step,
                'steps': self.k + 1, 'end': self.end}
