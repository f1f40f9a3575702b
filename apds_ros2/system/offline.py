"""The APDS composition with no ROS: the same World and the same three machines, wired with
exactly the links the lockstep graph has, so a run gives the simulator's results byte for
byte (test/test_offline.py checks it) at a fraction of the cost.

The links, per step k (docs/lockstep.md): the ECS publishes the state at t_k; every machine
reacts once to that state and to what the others said at step k-1; what they say at step k
reaches the ECS, and each other, at step k+1. An algorithm switch seen at step k takes effect
between steps k and k+1, the outgoing SS having reacted at k. This is the ceiling the ROS
graph is measured against (bench/), and what the many-workload experiment runs on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.agv import controllers
from apds_ros2.agv import machine as agv
from apds_ros2.delivery import machine as ds
from apds_ros2.ecs.scenario import DEFAULT_SCENARIO as TABLE1
from apds_ros2.ecs.scenario import (
    ScenarioRunner,
    check_against_track,
    load_scenario,
    parse_scenario,
)
from apds_ros2.ecs.world import World, rounded
from apds_ros2.package import Package
from apds_ros2.scheduler.machine import SchedulerMachine, SsInputs
from apds_ros2.track.geometry import Track, default_track, load_track


@dataclass
class OfflineOptions:
    """What a run takes; defaults are those of config/apds.yaml and config/ecs_sim.yaml."""

    scenario: str | dict = ''          # a path, a parsed YAML mapping, or '' for Table 1
    algorithm: str = ''                # '' = the scenario's
    track_file: str = ''
    agv: agv.AgvParams = field(default_factory=agv.AgvParams)
    controller: str = 'spec'           # or 'tracker' (apds_ros2/agv/tracker.py)
    ds: ds.DsParams = field(default_factory=ds.DsParams)
    step: float = c.CONTROL_PERIOD_S
    substeps: int = 10
    request_period: float = 1.0
    off_track_limit: float = 20.0
    initial_ss: str = c.FCFS           # the SS the manager activates first


def _scenario(spec: str | dict) -> Any:
    if isinstance(spec, dict):
        return parse_scenario(spec, source='<offline>', name=str(spec.get('name', 'offline')))
    if spec:
        return load_scenario(spec)
    return load_scenario(TABLE1)


def run_offline(options: OfflineOptions | None = None, track: Track | None = None,
                max_steps: int | None = None) -> dict[str, Any]:
    """One run; returns what the simulator node's ``results()`` would."""
    o = options or OfflineOptions()
    track = track or (load_track(o.track_file) if o.track_file else default_track())
    scenario = _scenario(o.scenario)
    check_against_track(scenario, track)
    world = World(track, algorithm=o.algorithm or scenario.algorithm, substeps=o.substeps,
                  off_track_limit=o.off_track_limit, pose=scenario.start)
    runner = ScenarioRunner(scenario, world)
    request_every = max(1, round(o.request_period / o.step))

    machines = {alg: SchedulerMachine(alg) for alg in c.ALGORITHMS}
    active = o.initial_ss
    ctl = controllers.make(o.controller, o.agv)
    agv_react, agv_params, agv_state = ctl.react, ctl.params, ctl.initial_state()
    ds_state = ds.DsState()
    sent_version, sent_algorithm = -1, None
    # What each machine said at the previous step, delivered at this one.
    velocity: agv.AgvOutputs | None = None
    pickup = delivered = None
    cmd_event: str | None = None
    selection: Package | None = None
    available: bool | None = None
    end = None
    k = 0
    while True:
        t = k * o.step
        if velocity is not None:
            world.set_velocity(velocity.x_velocity, velocity.y_velocity,
                               velocity.angular_velocity)
        if delivered is not None:
            world.deliver(delivered)
        if pickup is not None:
            world.pickup(pickup)
        if k > 0:
            world.advance(o.step, now=t)
        runner.apply_due(t)
        reason = runner.ended(t)
        queue = None
        if world.queue_version != sent_version or k % request_every == 0:
            sent_version = world.queue_version
            queue = [p.as_package() for p in world.queue]
        switch_to = None
        if world.algorithm != sent_algorithm:
            sent_algorithm = world.algorithm
            switch_to = world.algorithm
        if reason is not None:
            end = {'reason': reason, 'time': t}
            break
        if max_steps is not None and k >= max_steps:
            end = {'reason': f'max_steps {max_steps}', 'time': t}
            break

        # --- every machine reacts to step k ---------------------------------------------
        agv_state, velocity = agv_react(agv_state, agv.AgvInputs(
            t=t, x=world.x, y=world.y, theta=world.theta, e=world.e,
            start=cmd_event == 'start', stop=cmd_event == 'stop',
            turn_around=cmd_event == 'turn_around'), agv_params)
        ss = machines[active]
        ss_out = ss.react(SsInputs(t=t, queue=queue, available=available))
        ds_state, ds_out = ds.react(ds_state, ds.DsInputs(
            t=t, x=world.x, y=world.y, theta=world.theta, selection=selection,
            queue_ids=None if queue is None else frozenset(p.id for p in queue)),
            track, o.ds)
        if switch_to is not None and switch_to != active:
            machines[switch_to].load(ss.snapshot())
            active = switch_to
        selection = ss_out.selected
        pickup = ds_out.pickup
        delivered = None if ds_out.delivered is None else ds_out.delivered[0]
        available = ds_out.available
        cmd_event = None if ds_out.cmd is None else ds_out.cmd.action.value
        k += 1
    return {**world.results(), 'scenario': scenario.name, 'track': track.name,
            'mode': 'lockstep', 'step': o.step, 'steps': k + 1, 'end': end}


def results_equal(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Equal as the results files would be (floats rounded the same way)."""
    return rounded(a) == rounded(b)
