"""The ECS simulator node: a thin ROS 2 shell around the pure ``World`` (docs/simulator.md).

Each control step k (simulation time t_k = k * step): the inputs received so far are already
applied to the world; the world advances one step (none at k = 0); requests received on
/addRequest in lockstep mode and the scenario's events due at t_k are applied; then the
events, /request (on change and every request_period), /algorithm (on change; it is first
sent at construction, before step 0), the pose, e(t), /clock and /time are published (each
sample only if a reader has matched it), and in lockstep mode the tick of step k.

'realtime' mode steps on a wall timer of step / real_time_factor seconds. 'lockstep' mode
steps as soon as every lockstep member has acked the previous step and every message it
counted has arrived (apds_ros2.lockstep.coordinator, docs/lockstep.md).
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path
from typing import Any

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.publisher import Publisher
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from apds_interfaces.msg import (
    DeliveryReport,
    FleetState,
    PackageQueue,
    PackageRequest,
    PickupRequest,
    RunResults,
    SimEvent,
)
from apds_interfaces.srv import SubmitRequest
from apds_ros2 import constants as c
from apds_ros2 import latency_trace
from apds_ros2.ecs import world as w
from apds_ros2.ecs.config import PARAMETERS, checked_config
from apds_ros2.ecs.random_requests import RandomRequests
from apds_ros2.ecs.scenario import ScenarioRunner, load_inputs, vehicle_poses, with_vehicles
from apds_ros2.lockstep.coordinator import LockstepCoordinator
from apds_ros2.messages import package_to_msg, vehicle_of
from apds_ros2.node_support import declare, run_node
from apds_ros2.qos import qos_for

_KINDS = {
    w.ARRIVED: SimEvent.KIND_ARRIVED,
    w.PICKED_UP: SimEvent.KIND_PICKED_UP,
    w.DELIVERED: SimEvent.KIND_DELIVERED,
    w.REFUSED: SimEvent.KIND_REFUSED,
    w.OFF_TRACK: SimEvent.KIND_OFF_TRACK,
    w.BACK_ON_TRACK: SimEvent.KIND_BACK_ON_TRACK,
    w.ALGORITHM: SimEvent.KIND_ALGORITHM,
    # SimEvent has no lockstep kind: a dropped member goes out as a refusal on /ecs/ack.
    w.LOCKSTEP_DROPPED: SimEvent.KIND_REFUSED,
    # Nor a lost kind: the judge's verdict goes out as an off-track event, reason "... lost".
    w.LOST: SimEvent.KIND_OFF_TRACK,
    w.SAFETY: SimEvent.KIND_SAFETY,
    w.STALL: SimEvent.KIND_STALL,
}
START_POLL_S = 0.02        # lockstep: how often to check whether every participant joined
WATCHDOG_S = 0.05          # lockstep: ack timeouts, and the pace of a run with no members
FREE_RUN_BURST = 50        # lockstep with no members: steps per watchdog tick at most
MAX_PENDING_ADDS = 10_000  # lockstep: /addRequest messages held for the next step at most
# The samples in the order sent each step: /time last, since in real time it is what the
# nodes react to, with the pose of the same step already in.
_SAMPLE_ORDER = (c.X_POSITION, c.Y_POSITION, c.ANGLE_POSITION, c.ANGLE_POSITION_SPEC,
                 c.DISPLACEMENT, c.CLOCK, c.TIME)
READERS_REFRESH_S = 0.02   # wall s between asking which samples have a matched reader: well
                           # inside a joining node's settle time (lockstep/join.py)


class EcsSimNode(Node):
    """The course's e-commerce service, simulated: world, clock, package queue and judge."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(c.SIM_NODE, **kwargs)
        self.config = cfg = checked_config(
            {name: declare(self, name, default, text) for name, default, text in PARAMETERS})
        track, scenario = load_inputs(cfg)
        scenario = with_vehicles(scenario, cfg.vehicles)
        poses = vehicle_poses(scenario, track, safety_distance=cfg.safety_distance)
        self.world = w.World(track, algorithm=cfg.algorithm or scenario.algorithm,
                             substeps=cfg.physics_substeps, off_track_limit=cfg.off_track_limit,
                             lost_limit=cfg.lost_limit or None,
                             **({'pose': scenario.start} if poses is None else {
                                 'poses': poses, 'safety_distance': cfg.safety_distance,
                                 'stall_after': cfg.stall_after}))
        self.fleet = poses is not None   # docs/fleet.md: vehicle k's topics under /agv<k>
        self._vehicles = range(1, self.world.count + 1) if self.fleet else range(0)
        self._reports: list[tuple[int, int, int, Any]] = []   # (kind, vehicle, n, msg)
        self.runner = ScenarioRunner(scenario, self.world)
        self._buttons = RandomRequests(track.houses, cfg.seed)
        self.finished = False
        self._done = threading.Event()
        self._end: dict[str, Any] | None = None
        self._stopped = False
        self._k = -1                                   # the last step run
        self._tick_wall = 0.0                          # wall time of the last tick
        self._request_every = max(1, round(cfg.request_period / cfg.step))
        self._sent_queue_version = -1
        self._sent_algorithm: str | None = None
        self._pending_adds: list[PackageRequest] = []
        self._lockstep = cfg.mode == c.LOCKSTEP

        # (published name, course name, vehicle index) of every sample, in the order sent
        self._sample_order = [(topic, topic, 0) for topic in _SAMPLE_ORDER] if not self.fleet \
            else [(c.for_vehicle(topic, k), topic, k - 1) for k in self._vehicles
                  for topic in _SAMPLE_ORDER[:5]] + [(t, t, 0) for t in _SAMPLE_ORDER[5:]]
        outputs = [(Float64, name) for name, _, _ in self._sample_order if name != c.CLOCK]
        outputs += [(Clock, c.CLOCK), (PackageQueue, c.REQUEST), (String, c.ALGORITHM),
                    (SimEvent, c.EVENTS), (RunResults, c.RESULTS)]
        if self.fleet:
            outputs.append((FleetState, c.FLEET_STATE))
        self._pubs: dict[str, Publisher] = {
            topic: self.create_publisher(msg_type, topic, qos_for(topic))
            for msg_type, topic in outputs}

        # The periodic samples (volatile: a late reader gets the next one), each with one
        # message reused, since publish() serialises at once. A sample no reader has matched
        # is not built or sent (in lockstep nobody reads /time, /clock or /AVGanglePosition):
        # it would reach no one, and it is not counted either, so the counts stay exact.
        self._samples: dict[str, tuple[Publisher, Any]] = {
            name: (self._pubs[name], Float64(check_fields=False))
            for name, _, _ in self._sample_order if name != c.CLOCK}
        self._samples[c.CLOCK] = (self._pubs[c.CLOCK], Clock())
        self._trace = latency_trace.from_parameter(self)   # opt-in: bench/bench_latency.py
        self._read: list[tuple[str, int, Publisher, Any]] = []   # the samples with a reader
        self._read_at = -float('inf')                       # wall time of that answer

        self._coordinator: LockstepCoordinator | None = None
        if self._lockstep:
            self._coordinator = LockstepCoordinator(
                self, expected=cfg.lockstep_participants, ack_timeout_s=cfg.lockstep_ack_timeout,
                on_dropped=self._on_dropped, on_progress=self._pump)
            self._coordinator.declare_own_topics(self._pubs)
        # The simulator owns the algorithm: /algorithm (latched) goes out now, before step 0,
        # so that the lifecycle manager activates the right SS at bring-up. In lockstep it is
        # counted at step 0 like any output (docs/lockstep.md); step 0 does not send it again.
        self._sent_algorithm = self.world.algorithm
        self._send(self._pubs[c.ALGORITHM], String(data=self.world.algorithm))
        inputs = [(Float64, c.X_VELOCITY, self._on_x_velocity),
                  (Float64, c.Y_VELOCITY, self._on_y_velocity),
                  (Float64, c.ANGULAR_VELOCITY, self._on_angular_velocity)]
        if self.fleet:
            inputs = [(Float64, c.for_vehicle(topic, k),
                       lambda msg, k=k, key=key, topic=topic: self.world.set_velocity(
                           **{key: msg.data}, topic=c.for_vehicle(topic, k), vehicle=k))
                      for k in self._vehicles for topic, key in (
                          (c.X_VELOCITY, 'vx'), (c.Y_VELOCITY, 'vy'),
                          (c.ANGULAR_VELOCITY, 'omega'))]
        inputs += [(PickupRequest, c.PICKUP, self._on_pickup),
                   (DeliveryReport, c.DELIVERED, self._on_delivered)]
        for msg_type, topic, callback in inputs:
            if self._coordinator is not None:
                self._coordinator.subscribe(msg_type, topic, callback)
            else:
                self.create_subscription(msg_type, topic, callback, qos_for(topic))
        # Not gated: anyone may add a request (tests, the web page); lockstep applies it at
        # the next step boundary.
        self.create_subscription(PackageRequest, c.ADD_REQUEST, self._on_add_request,
                                 qos_for(c.ADD_REQUEST))
        self.create_service(SubmitRequest, c.SUBMIT_REQUEST, self._srv_submit)
        self.create_service(Trigger, c.ADD_RANDOM, self._srv_add_random)
        self.create_service(Trigger, c.SET_EDF, self._srv_set_edf)
        self.create_service(Trigger, c.SET_FCFS, self._srv_set_fcfs)
        self.create_service(Trigger, c.RESET, self._srv_reset)   # the Reset button

        if self._lockstep:
            self._start_timer = self.create_timer(START_POLL_S, self._try_start)
            self.create_timer(WATCHDOG_S, self._watchdog)
        else:
            self._step_timer = self.create_timer(cfg.step / cfg.real_time_factor,
                                                 self._realtime_step)
        self.get_logger().info(
            f'{cfg.mode} run of scenario {scenario.name!r} ({scenario.total_requests} requests) '
            f'on track {track.name!r}, {self.world.algorithm}, step {cfg.step:g} s'
            + (f', waiting for {", ".join(cfg.lockstep_participants) or "no one"}'
               if self._lockstep else f', x{cfg.real_time_factor:g} real time'))

    # --- for in-process users ---------------------------------------------------------------
    def results(self) -> dict[str, Any]:
        """The judge's record so far (docs/simulator.md, 'Results')."""
        return {
            **self.world.results(),
            'scenario': self.runner.scenario.name,
            'track': self.world.track.name,
            'mode': self.config.mode,
            'step': self.config.step,
            'steps': self._k + 1,
            'end': self._end,
        }

    def wait_finished(self, timeout: float | None = None) -> bool:
        """Block until the scenario ends (True) or ``timeout`` wall seconds pass (False)."""
        return self._done.wait(timeout)

    @property
    def done(self) -> threading.Event:
        """Set when the scenario has ended and its results are final."""
        return self._done

    # --- inputs ----------------------------------------------------------------------------
    def _on_x_velocity(self, msg: Float64) -> None:
        self.world.set_velocity(vx=msg.data, topic=c.X_VELOCITY)
        self._flush_events()

    def _on_y_velocity(self, msg: Float64) -> None:
        self.world.set_velocity(vy=msg.data, topic=c.Y_VELOCITY)
        self._flush_events()

    def _on_angular_velocity(self, msg: Float64) -> None:
        self.world.set_velocity(omega=msg.data, topic=c.ANGULAR_VELOCITY)
        self._flush_events()

    def _on_pickup(self, msg: PickupRequest) -> None:
        if self.fleet and self._lockstep:
            self._reports.append((1, vehicle_of(msg.vehicle), len(self._reports), msg))
            return
        self.world.pickup(int(msg.id), vehicle=vehicle_of(msg.vehicle))
        self._flush_events()

    def _on_delivered(self, msg: DeliveryReport) -> None:
        if self.fleet and self._lockstep:
            self._reports.append((0, vehicle_of(msg.vehicle), len(self._reports), msg))
            return
        self.world.deliver(int(msg.id), vehicle=vehicle_of(msg.vehicle))

    def _apply_reports(self) -> None:
        """A fleet's step's drop-offs, then its pickups, each in vehicle order: the same
        order whatever order DDS brought them in (system/composition.py applies them so)."""
        reports, self._reports = sorted(self._reports, key=lambda r: r[:3]), []
        for kind, vehicle, _, msg in reports:
            if kind == 0:
                self.world.deliver(int(msg.id), vehicle=vehicle)
            else:
                self.world.pickup(int(msg.id), vehicle=vehicle)
        self._flush_events()

    def _on_add_request(self, msg: PackageRequest) -> None:
        if self._lockstep:
            if len(self._pending_adds) >= MAX_PENDING_ADDS:
                self.world.record_event(w.REFUSED, topic=c.ADD_REQUEST, reason=(
                    f'{MAX_PENDING_ADDS} requests already wait for the next step'))
                self._flush_events()
                return
            self._pending_adds.append(msg)
        else:
            self._add(msg, c.ADD_REQUEST, w.FROM_TOPIC)

    def _add(self, msg: PackageRequest, topic: str, source: str) -> w.Decision:
        decision = self.world.add_request(
            int(msg.house_number), msg.delivery_time, msg.deadline, msg.location_x,
            msg.location_y, topic=topic, source=source)
        self._flush_events()
        return decision

    def _srv_submit(self, request: SubmitRequest.Request,
                    response: SubmitRequest.Response) -> SubmitRequest.Response:
        d = self._add(request.request, c.SUBMIT_REQUEST, w.FROM_SERVICE)
        response.accepted, response.id, response.reason = d.accepted, d.package_id, d.reason
        return response

    def _srv_add_random(self, _request: Trigger.Request,
                        response: Trigger.Response) -> Trigger.Response:
        d = self.world.add_random(self._buttons)
        self._flush_events()
        response.success = d.accepted
        if d.accepted:
            p = self.world.packages[d.package_id]
            response.message = (f'package {p.id}: house {p.house}, delivery_time '
                                f'{p.delivery_time:g} s, deadline {p.deadline:g} s')
        else:
            response.message = d.reason
        return response

    def _srv_set_edf(self, _request: Trigger.Request,
                     response: Trigger.Response) -> Trigger.Response:
        return self._set_algorithm(c.EDF, c.SET_EDF, response)

    def _srv_set_fcfs(self, _request: Trigger.Request,
                      response: Trigger.Response) -> Trigger.Response:
        return self._set_algorithm(c.FCFS, c.SET_FCFS, response)

    def _srv_reset(self, _request: Trigger.Request,
                   response: Trigger.Response) -> Trigger.Response:
        """The Reset button: the queue emptied (the carried package too), the AGV back at the
        start pose and standing still; the clock runs on and delivered records are kept."""
        world = self.world
        dropped = world.reset(self.runner.scenario.start)
        self._flush_events()
        response.success = True
        response.message = (f'reset at {world.time:.1f} s: {len(dropped)} package(s) removed, '
                            f'AGV at ({world.x:g}, {world.y:g})')
        self.get_logger().info(response.message)
        return response

    def _set_algorithm(self, name: str, topic: str,
                       response: Trigger.Response) -> Trigger.Response:
        d = self.world.set_algorithm(name, topic=topic)
        self._flush_events()
        response.success = d.accepted
        response.message = f'{name} from the next step on' if d.accepted else d.reason
        return response

    # --- stepping --------------------------------------------------------------------------
    def _realtime_step(self) -> None:
        if not self._stopped:
            self._k += 1
            self._run_step(self._k)

    def _try_start(self) -> None:
        co = self._coordinator
        if not co.ready_to_start():
            missing = co.missing()
            self.get_logger().info(
                f'lockstep: waiting for {", ".join(missing)} to join' if missing else
                'lockstep: waiting for the members\' subscriptions to match',
                throttle_duration_sec=1.0)
            return
        self._start_timer.cancel()
        self.destroy_timer(self._start_timer)
        members = ', '.join(sorted(co.members)) or 'no one'
        self.get_logger().info(f'lockstep: starting with {members}')
        self._k = 0
        self._run_step(0)
        self._pump()

    def _pump(self) -> None:
        """Run the next steps while the barrier lets them through."""
        if self._k < 0 or self._stopped:
            return
        for _ in range(FREE_RUN_BURST):
            if self._stopped or not self._coordinator.step_complete():
                return
            self._k += 1
            self._run_step(self._k)

    def _watchdog(self) -> None:
        if self._k < 0 or self._stopped:
            return
        co = self._coordinator
        co.check_timeouts()
        self._pump()
        # Every member acked yet the step does not close: a counted message never arrived
        # (a writer that had not matched us, or a second writer on a gated topic).
        waited = time.monotonic() - self._tick_wall
        if waited > 2 * self.config.lockstep_ack_timeout:
            self.get_logger().warning(
                f'lockstep: step {co.step} open for {waited:.0f} s: {co.stall_report()}',
                throttle_duration_sec=5.0)

    def _on_dropped(self, name: str, reason: str) -> None:
        self.get_logger().warning(f'lockstep: dropped {name}: {reason}')
        self.world.record_event(w.LOCKSTEP_DROPPED, topic=c.ACK, detail=name,
                                reason=f'lockstep member {name} dropped: {reason}')
        self._flush_events()

    def _run_step(self, k: int) -> None:
        step = self.config.step
        t = k * step
        if self._reports:
            self._apply_reports()
        if k > 0:
            self.world.advance(step, now=t)
        adds, self._pending_adds = self._pending_adds, []
        for msg in adds:
            self._add(msg, c.ADD_REQUEST, w.FROM_TOPIC)
        self.runner.apply_due(t)
        reason = None if self.finished else self.runner.ended(t)
        self._flush_events()
        if reason is not None:
            self._finish(reason, t)
        self._publish_state(k, t)
        if self._coordinator is not None:
            self._coordinator.publish_tick(k, t)
            self._tick_wall = time.monotonic()
        if reason is not None:
            if self.config.stop_at_end:
                self._stopped = True
                if not self._lockstep:
                    self._step_timer.cancel()
            self._done.set()

    def _finish(self, reason: str, t: float) -> None:
        self.finished = True
        self._end = {'reason': reason, 'time': t}
        path = self.config.results_file
        r = self.results()
        # Logged before the file is written: a supervisor that stops the processes once the
        # file appears (system/supervisor.py) has read this line's wall time by then.
        self.get_logger().info(
            f'run complete at {t:.1f} s ({reason}): {r["delivered"]}/{r["requested"]} '
            f'delivered, max lateness {r["max_lateness"]}, makespan {r["makespan"]}'
            + (f', results to {path}' if path else ''))
        if path:
            try:
                Path(path).parent.mkdir(parents=True, exist_ok=True)
                Path(path).write_text(w.results_json(r))
            except OSError as exc:   # the run is over all the same: say so and go on
                self.get_logger().error(f'results not written to {path}: {exc}')
                path = ''
        self.publish_record(reason, t, r)
        self._send(self._pubs[c.EVENTS], SimEvent(kind=SimEvent.KIND_RUN_COMPLETE,
                                                  detail=path, time=t))

    def publish_record(self, reason: str, t: float | None = None,
                       record: dict[str, Any] | None = None) -> None:
        """The judge's record on /ecs/results (latched): at the run's end, or when a runner
        stops the simulator before it (reason 'stopped'), so that a bag of the run holds it."""
        self._send(self._pubs[c.RESULTS], RunResults(
            time=self.world.time if t is None else t, reason=reason,
            results_json=w.results_json(self.results() if record is None else record)))

    # --- output ----------------------------------------------------------------------------
    def _send(self, pub: Publisher, msg: Any) -> None:
        if self._coordinator is not None:
            self._coordinator.publish(pub, msg)
        else:
            pub.publish(msg)

    def _flush_events(self) -> None:
        events = self.world.drain_events()
        if not events:
            return
        log = self.get_logger()
        for ev in events:
            if ev.kind in (w.REFUSED, w.OFF_TRACK, w.LOST, w.SAFETY, w.STALL):
                log.warning(f'{ev.time:.1f} s {ev.kind} {ev.topic} {ev.package_id}: {ev.reason}')
            elif ev.kind != w.BACK_ON_TRACK:
                log.info(f'{ev.time:.1f} s {ev.kind} {ev.package_id}: {ev.detail}')
            self._send(self._pubs[c.EVENTS], SimEvent(
                kind=_KINDS[ev.kind], package_id=ev.package_id, topic=ev.topic,
                reason=ev.reason, detail=ev.detail, time=ev.time, vehicle=ev.vehicle))

    def _publish_state(self, k: int, t: float) -> None:
        world, pubs = self.world, self._pubs
        if world.queue_version != self._sent_queue_version or k % self._request_every == 0:
            self._sent_queue_version = world.queue_version
            self._send(pubs[c.REQUEST], PackageQueue(time=t, packages=[
                package_to_msg(p.as_package()) for p in world.queue]))
        if world.algorithm != self._sent_algorithm:
            self._sent_algorithm = world.algorithm
            self._send(pubs[c.ALGORITHM], String(data=world.algorithm))
        now = time.monotonic()
        if now - self._read_at >= READERS_REFRESH_S:
            # A graph query per sample and step cost about what sending it does; a reader
            # that matches is seen within READERS_REFRESH_S (in real time: at every step).
            self._read_at = now
            self._read = [(base, i, *self._samples[name]) for name, base, i in
                          self._sample_order if self._samples[name][0].get_subscription_count()]
        v = world.vehicles
        values = {c.X_POSITION: [p.x for p in v], c.Y_POSITION: [p.y for p in v],
                  c.ANGLE_POSITION: [p.theta for p in v],
                  c.ANGLE_POSITION_SPEC: [p.theta for p in v], c.DISPLACEMENT: [p.e for p in v],
                  c.TIME: [t]}
        send, trace = self._send, self._trace
        if self.fleet:
            send(pubs[c.FLEET_STATE], FleetState(
                time=t, vehicle=list(self._vehicles), x=values[c.X_POSITION],
                y=values[c.Y_POSITION], theta=values[c.ANGLE_POSITION], s=[p.s for p in v]))
        for topic, i, pub, msg in self._read:
            if topic == c.CLOCK:
                msg.clock.sec, msg.clock.nanosec = divmod(round(t * 1e9), 1_000_000_000)
            else:
                msg.data = float(values[topic][i])
                if trace is not None and topic == c.DISPLACEMENT:
                    trace.hold(latency_trace.SAMPLE, k, msg.data)
            send(pub, msg)


def _make_node() -> EcsSimNode:
    try:
        return EcsSimNode()
    except (ValueError, ParameterException) as exc:   # a bad parameter, scenario or track
        rclpy.logging.get_logger(c.SIM_NODE).fatal(str(exc))   # file: say which, and stop
        raise SystemExit(2) from exc


def main(args: list[str] | None = None) -> None:
    """Run the simulator until Ctrl-C (parameters: config/ecs_sim.yaml, docs/simulator.md)."""
    try:
        run_node(_make_node, args)
    except RuntimeError as exc:   # rcl's RCLError: e.g. a params file that is not YAML
        if 'params file' not in str(exc):
            raise
        rclpy.logging.get_logger(c.SIM_NODE).fatal(str(exc).split(', at ')[0])
        raise SystemExit(2) from exc


if __name__ == '__main__':
    main(sys.argv)
