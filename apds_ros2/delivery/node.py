"""The delivery-service lifecycle node: adapts pose, /apds/selected and /request to the DS
machine's inputs, and its outputs to /apds/cmd, /pickup, /delivered and /apds/available.

Recovery (docs/reliability.md): the node checkpoints the machine's state on /apds/ds/state
(latched) whenever it changes; a restarted DS is given the last checkpoint through
``~/load_checkpoint`` before it is activated and carries on from it. Which selections are
taken and when a stalled AGV gets its leg's command again, the machine decides
(delivery/machine.py); the node converts messages and logs what the machine says happened.
"""

from __future__ import annotations

import math

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from std_msgs.msg import Float64

from apds_interfaces.msg import (
    AgvCommand,
    Availability,
    DeliveryReport,
    DeliveryStatus,
    PackageQueue,
    PickupRequest,
    Selection,
)
from apds_interfaces.srv import SetDeliveryStatus
from apds_ros2 import constants as c
from apds_ros2.delivery import machine as m
from apds_ros2.lifecycle_node import ApdsLifecycleNode
from apds_ros2.messages import (
    command_to_msg,
    message_problem,
    package_from_msg,
    state_from_status,
    status_msg,
    vehicle_of,
)
from apds_ros2.node_support import declare, guarded, run_node
from apds_ros2.track.geometry import Track, default_track, load_track

LOAD_CHECKPOINT = c.DS_LOAD_CHECKPOINT  # SetDeliveryStatus: the manager restores a restarted DS


def _key(s: m.DsState) -> tuple:
    """What a checkpoint holds (changes of pose and stillness are not worth one)."""
    return (s.phase, s.package, s.waiting, s.announced, s.seq, s.last_delivered_id, s.reports,
            s.reported_at, s.delivered_count)


class DeliveryNode(ApdsLifecycleNode):
    """Carries each selected package to its house and the AGV back to the station."""

    def __init__(self, **kwargs) -> None:
        super().__init__(c.DS_NODE, **kwargs)
        self.declare_vehicle()
        self._track_file = declare(self, 'track_file', '',
                                   'Track file (docs/track.md); empty = the course track.')
        self._values = dict(
            arrival_radius=declare(self, 'arrival_radius', c.ARRIVAL_RADIUS_FT,
                                   'ft: within this of a house or the station counts as there',
                                   low=0.0),
            resend_after=declare(self, 'resend_after', 1.0,
                                 's: send /delivered again while the id is still queued',
                                 low=0.0),
            max_reports=declare(self, 'max_reports', 5,
                                '/delivered sends before returning unconfirmed'),
            stall_after=declare(
                self, 'stall_after', 2.0, 's: the AGV standing still this long on a leg (or '
                'moving this long at a house) gets the leg\'s command again', low=0.0),
            direction_rule=declare(
                self, 'direction_rule', m.DirectionRule.EXPECTED_TIME.value,
                "the way round: 'expected_time' (distance at speed plus the turn-around "
                "if the AGV faces the other way), 'shorter_way' (distance only) or "
                "'one_way' (a fleet's: always the flow's way, docs/fleet.md)"),
            speed=declare(self, 'speed', c.STRAIGHT_SPEED_FTPS,
                          "ft/s: the AGV's straight speed, to reckon a way's time", low=0.0),
            turn_around_rate=declare(
                self, 'turn_around_rate', math.pi / 8,
                "rad/s: the AGV's turn-around rate (its own parameter of that name): a "
                'turn-around, half a turn, costs pi / rate s (8 s at pi/8)', low=0.0),
        )
        self._params = m.DsParams()
        self._track: Track | None = None
        self._state = m.DsState()
        self._pose = {'x': math.nan, 'y': math.nan, 'theta': math.nan}
        self._queue_ids: frozenset[int] | None = None    # this step's /request, if any
        self._sent_key: tuple | None = None
        self.reissued = 0                                 # leg commands issued again
        self._fresh = False       # a fleet vehicle's first state waits for its first pose

    @property
    def phase(self) -> str:
        """The DS machine's phase (a DeliveryStatus.PHASE_* value)."""
        return self._state.phase.value

    # --- lifecycle ------------------------------------------------------------------------
    @guarded
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._params = m.DsParams(**self._values)
        self._track = load_track(self._track_file) if self._track_file else default_track()
        self._state = m.resumed(self._state, m.DsState())
        self._fresh = bool(self.vehicle)
        self.lifecycle_publishers([(c.CMD, AgvCommand), (c.PICKUP, PickupRequest),
                                   (c.DELIVERED, DeliveryReport), (c.AVAILABLE, Availability),
                                   (c.DS_STATE, DeliveryStatus)])
        self.service(SetDeliveryStatus, LOAD_CHECKPOINT, self._load_checkpoint)
        gate = self.make_gate(self._on_step)
        inputs = [gate.subscribe(Float64, self.topic(topic),
                                 lambda msg, key=key: self._sensed(key, msg))
                  for topic, key in ((c.X_POSITION, 'x'), (c.Y_POSITION, 'y'),
                                     (c.ANGLE_POSITION, 'theta'))]
        # /apds/selected has a writer only while an SS is configured: not waited for.
        gate.subscribe(Selection, c.SELECTED, self._on_selection)
        inputs.append(gate.subscribe(PackageQueue, c.REQUEST, self._on_queue))
        self.join_when_settled(inputs)
        self.get_logger().info(f'configured on track {self._track.name!r} '
                               f'({self._track.length:.0f} ft)')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._sent_key = None            # checkpoint at the first step: a new writer has none
        self._state = m.activated(self._state)
        return super().on_activate(state)

    # --- recovery -------------------------------------------------------------------------
    def _load_checkpoint(self, request: SetDeliveryStatus.Request,
                         response: SetDeliveryStatus.Response) -> SetDeliveryStatus.Response:
        def load() -> str:
            s = self._state = m.resumed(self._state, state_from_status(request.status))
            self._fresh = False
            message = (f'resuming {s.phase.value}' + (
                f' with package {s.package.id}' if s.package else '') + f', seq {s.seq}')
            self.get_logger().info(f'checkpoint loaded: {message}')
            return message
        return self.answer_load(response, load)

    # --- inputs ---------------------------------------------------------------------------
    def _sensed(self, key: str, msg: Float64) -> None:
        value = float(msg.data)
        if math.isfinite(value):
            self._pose[key] = value

    def _on_selection(self, msg: Selection) -> None:
        if self.vehicle and vehicle_of(msg.vehicle) != self.vehicle:
            return                       # another vehicle's (the SS's topic is shared)
        p, log = msg.package, self.get_logger()
        reason = message_problem(p)
        if reason is not None:
            log.error(f'ignored selection of package {p.id}: {reason}')
            return
        self._state, verdict = m.offer(self._state, package_from_msg(p), self._params)
        if verdict is m.Verdict.REPEAT:
            log.info(m.refusal(verdict, p.id, self._params))
        elif verdict is not m.Verdict.TAKEN:
            log.error(m.refusal(verdict, p.id, self._params))

    def _on_queue(self, msg: PackageQueue) -> None:
        self._queue_ids = frozenset(int(p.id) for p in msg.packages)
        self._state = m.see_queue(self._state, self._queue_ids)

    # --- reaction -------------------------------------------------------------------------
    def _on_step(self, step: int, t: float) -> None:
        pubs = self._pubs
        if self._track is None or not self.active:
            return
        if any(math.isnan(v) for v in self._pose.values()):
            return   # no pose from the ECS yet
        if self._fresh:
            self._fresh = False
            self._state = m.resumed(self._state, m.start_state(
                self._track, self._pose['x'], self._pose['y'], self._params))
        inp = m.DsInputs(t=t, queue_ids=self._queue_ids, **self._pose)
        self._queue_ids = None
        self._state, out = m.react(self._state, inp, self._track, self._params)
        gate, log, s = self._gate, self.get_logger(), self._state
        if out.problem:
            log.error(out.problem)
        if out.pickup is not None:
            gate.publish(pubs[c.PICKUP], PickupRequest(id=out.pickup, time=t,
                                                         vehicle=self.vehicle))
            log.info(f'picking up package {out.pickup} at t={t:.1f} s')
        if out.delivered is not None:
            pid, when = out.delivered
            gate.publish(pubs[c.DELIVERED], DeliveryReport(id=pid, time=when,
                                                            vehicle=self.vehicle))
            log.info(f'delivered package {pid} at t={when:.1f} s')
        if out.reissued is not None:
            self.reissued += 1
            log.warning(out.reissued)
        if out.cmd is not None:
            gate.publish(pubs[c.CMD], command_to_msg(out.cmd, t))
        if out.available is not None:
            gate.publish(pubs[c.AVAILABLE], Availability(
                available=out.available, last_delivered_id=s.last_delivered_id, time=t,
                vehicle=self.vehicle))
        key = _key(s)
        if key != self._sent_key:
            self._sent_key = key
            gate.publish(pubs[c.DS_STATE], status_msg(s, t))


def main(args: list[str] | None = None) -> None:
    run_node(DeliveryNode, args)
