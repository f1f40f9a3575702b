"""The delivery-service lifecycle node: adapts pose, /apds/selected and /request to the DS
machine's inputs, and its outputs to /apds/cmd, /pickup, /delivered and /apds/available.

Recovery (docs/reliability.md): the node checkpoints the machine's state on /apds/ds/state
(latched) whenever it changes; a restarted DS is given the last checkpoint through
``~/load_checkpoint`` before it is activated and carries on from it. A selection is taken once:
a repeat of the package on board or kept, or of one that has left the ECS queue (delivered),
is ignored. When the AGV stands still for ``stall_after`` s on a leg it should be
driving (a restarted AGV waits for a command), the leg's command is issued again, planned
from where the AGV is; when it keeps moving at a house, the stop is.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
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
from apds_ros2.lockstep.join import JOIN_SETTLE_PARAMETER, join_when_settled
from apds_ros2.lockstep.participant import LockstepParticipant
from apds_ros2.messages import message_problem, package_from_msg, state_from_status, status_msg
from apds_ros2.node_support import declare, guarded, run_node
from apds_ros2.package import Package
from apds_ros2.qos import qos_for
from apds_ros2.track.geometry import CCW, CW, Track, default_track, load_track

_ACTION = {m.Action.STOP: AgvCommand.ACTION_STOP, m.Action.START: AgvCommand.ACTION_START,
           m.Action.TURN_AROUND: AgvCommand.ACTION_TURN_AROUND}
_DIRECTION = {CCW: AgvCommand.DIRECTION_CCW, CW: AgvCommand.DIRECTION_CW, 0: 0}
LOAD_CHECKPOINT = c.DS_LOAD_CHECKPOINT  # SetDeliveryStatus: the manager restores a restarted DS
MAX_SELECTIONS = 100                    # selections held for the machine at most


def _key(s: m.DsState) -> tuple:
    """What a checkpoint holds (changes of pose and stillness are not worth one)."""
    return (s.phase, s.package, s.waiting, s.announced, s.seq, s.last_delivered_id, s.reports,
            s.reported_at, s.delivered_count)


class DeliveryNode(LifecycleNode):
    """Carries each selected package to its house and the AGV back to the station."""

    def __init__(self, **kwargs) -> None:
        super().__init__(c.DS_NODE, **kwargs)
        self._lockstep = declare(self, 'lockstep', False,
                                 'React to the simulator\'s lockstep ticks instead of /time.')
        self._track_file = declare(self, 'track_file', '',
                                   'Track file (docs/track.md); empty = the course track.')
        self._params = m.DsParams(
            arrival_radius=declare(self, 'arrival_radius', c.ARRIVAL_RADIUS_FT,
                                   'ft: within this of a house or the station counts as there',
                                   low=0.0),
            resend_after=declare(self, 'resend_after', 1.0,
                                 's: send /delivered again while the id is still queued',
                                 low=0.0),
            max_reports=declare(self, 'max_reports', 5,
                                '/delivered sends before returning unconfirmed'),
        )
        self._join_settle = declare(self, *JOIN_SETTLE_PARAMETER, low=0.0)
        self._stall_after = declare(
            self, 'stall_after', 2.0, 's: the AGV standing still this long on a leg (or moving '
            'this long at a house) gets the leg\'s command again', low=0.0)
        self._track: Track | None = None
        self._state = m.DsState()
        self._pose = {'x': math.nan, 'y': math.nan, 'theta': math.nan}
        self._selections: deque[Package] = deque()
        self._queue_ids: frozenset[int] | None = None    # this step's /request, if any
        self._known_queue: frozenset[int] = frozenset()  # the latest /request's ids
        self._gone: set[int] = set()                      # ids seen queued, then not
        self._reannounce = False
        self._sent_key: tuple | None = None
        self._unsettled_since: float | None = None
        self._reissued_at: float | None = None
        self.reissued = 0                                 # leg commands issued again
        self._gate: LockstepParticipant | None = None
        self._pubs: dict[str, object] = {}
        self._restore_srv = None

    # --- lifecycle ------------------------------------------------------------------------
    @guarded
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._track = load_track(self._track_file) if self._track_file else default_track()
        self._state = m.DsState()
        self._selections.clear()
        for topic, mtype in ((c.CMD, AgvCommand), (c.PICKUP, PickupRequest),
                             (c.DELIVERED, DeliveryReport), (c.AVAILABLE, Availability),
                             (c.DS_STATE, DeliveryStatus)):
            self._pubs[topic] = self.create_lifecycle_publisher(mtype, topic, qos_for(topic))
        self._restore_srv = self.create_service(SetDeliveryStatus, LOAD_CHECKPOINT,
                                                self._load_checkpoint)
        gate = LockstepParticipant(self, lockstep=self._lockstep, on_step=self._on_step)
        inputs = [gate.subscribe(Float64, topic, lambda msg, key=key: self._sensed(key, msg))
                  for topic, key in ((c.X_POSITION, 'x'), (c.Y_POSITION, 'y'),
                                     (c.ANGLE_POSITION, 'theta'))]
        # /apds/selected has a writer only while an SS is configured: not waited for.
        gate.subscribe(Selection, c.SELECTED, self._on_selection)
        inputs.append(gate.subscribe(PackageQueue, c.REQUEST, self._on_queue))
        self._gate = gate
        join_when_settled(self, gate, inputs, self._join_settle)
        self.get_logger().info(f'configured on track {self._track.name!r} '
                               f'({self._track.length:.0f} ft)')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._sent_key = None            # checkpoint at the first step: a new writer has none
        self._unsettled_since = self._reissued_at = None
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return super().on_deactivate(state)

    @guarded
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    @guarded
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _teardown(self) -> None:
        if self._gate is not None:
            self._gate.close()
            self._gate = None
        for pub in self._pubs.values():
            self.destroy_publisher(pub)
        self._pubs.clear()
        if self._restore_srv is not None:
            self.destroy_service(self._restore_srv)
            self._restore_srv = None

    @property
    def active(self) -> bool:
        pub = self._pubs.get(c.CMD)
        return pub is not None and pub.is_activated

    # --- recovery -------------------------------------------------------------------------
    def _load_checkpoint(self, request: SetDeliveryStatus.Request,
                         response: SetDeliveryStatus.Response) -> SetDeliveryStatus.Response:
        if self.active:
            response.success, response.message = False, 'refused: node is active'
            return response
        try:
            self._state = state_from_status(request.status)
        except ValueError as exc:
            response.success, response.message = False, f'refused: {exc}'
            return response
        s = self._state
        self._selections.clear()
        response.success = True
        response.message = (f'resuming {s.phase.value}' + (
            f' with package {s.package.id}' if s.package else '') + f', seq {s.seq}')
        self.get_logger().info(f'checkpoint loaded: {response.message}')
        return response

    # --- inputs ---------------------------------------------------------------------------
    def _sensed(self, key: str, msg: Float64) -> None:
        value = float(msg.data)
        if math.isfinite(value):
            self._pose[key] = value

    def _on_selection(self, msg: Selection) -> None:
        p, log, s = msg.package, self.get_logger(), self._state
        reason = message_problem(p)
        if reason is not None:
            log.error(f'ignored selection of package {p.id}: {reason}')
            return
        held = {q.id for q in self._selections}
        if ((s.package is not None and p.id == s.package.id)
                or (s.waiting is not None and p.id == s.waiting.id) or p.id in held):
            log.info(f'selection of package {p.id} repeated: already taken')
            return
        gone = p.id == s.last_delivered_id or p.id in self._gone
        if gone or len(self._selections) >= MAX_SELECTIONS:
            log.error(f'ignored selection of package {p.id}: ' + (
                'it has left the ECS queue (delivered)' if gone else
                f'{MAX_SELECTIONS} selections already wait'))
            self._reannounce = True      # the SS thinks the AGV busy: tell it otherwise
            return
        self._selections.append(package_from_msg(p))

    def _on_queue(self, msg: PackageQueue) -> None:
        ids = frozenset(int(p.id) for p in msg.packages)
        self._gone |= self._known_queue - ids
        self._gone -= ids           # an id queued again (a bridge's course simulator may)
        self._queue_ids = self._known_queue = ids

    # --- reaction -------------------------------------------------------------------------
    def _on_step(self, step: int, t: float) -> None:
        pubs = self._pubs
        if self._track is None or not self.active:
            return
        if any(math.isnan(v) for v in self._pose.values()):
            return   # no pose from the ECS yet
        # One selection per reaction, and only when the machine can keep it.
        selection = None
        if self._selections and self._state.waiting is None:
            selection = self._selections.popleft()
        inp = m.DsInputs(t=t, selection=selection, queue_ids=self._queue_ids, **self._pose)
        self._queue_ids = None
        before = self._state
        self._state, out = m.react(before, inp, self._track, self._params)
        gate, log = self._gate, self.get_logger()
        if out.problem:
            log.error(out.problem)
        if out.pickup is not None:
            gate.publish(pubs[c.PICKUP], PickupRequest(id=out.pickup, time=t))
            log.info(f'picking up package {out.pickup} at t={t:.1f} s')
        if out.delivered is not None:
            pid, when = out.delivered
            gate.publish(pubs[c.DELIVERED], DeliveryReport(id=pid, time=when))
            log.info(f'delivered package {pid} at t={when:.1f} s')
        cmd = out.cmd
        if cmd is None:
            cmd = self._watchdog(t)
        if cmd is not None:
            self._send(cmd, t)
        available = out.available
        s = self._state
        if (available is None and self._reannounce and s.phase is m.Phase.AT_STATION
                and s.package is None and s.waiting is None and not self._selections):
            available = True
        self._reannounce = False
        if available is not None:
            gate.publish(pubs[c.AVAILABLE], Availability(
                available=available, last_delivered_id=s.last_delivered_id, time=t))
        if _key(s) != self._sent_key:
            self._sent_key = _key(s)
            gate.publish(pubs[c.DS_STATE], status_msg(s, t))

    def _send(self, k: m.Command, t: float) -> None:
        self._gate.publish(self._pubs[c.CMD], AgvCommand(
            action=_ACTION[k.action], direction=_DIRECTION[k.direction], target_x=k.target_x,
            target_y=k.target_y, package_id=k.package_id, seq=k.seq, time=t))

    def _watchdog(self, t: float) -> m.Command | None:
        """The leg's command again when the AGV does not do what the phase needs."""
        s = self._state
        if s.phase is m.Phase.DELIVERING:
            stalled = s.still_since is None       # should stand, keeps moving
        elif s.phase in (m.Phase.TO_HOUSE, m.Phase.RETURNING):
            stalled = s.still_since is not None   # should drive, stands
        else:
            stalled = False
        if not stalled:
            self._unsettled_since = None
            return None
        if self._unsettled_since is None:
            self._unsettled_since = t
        if t - self._unsettled_since < self._stall_after - 1e-9 or (
                self._reissued_at is not None and t - self._reissued_at < self._stall_after):
            return None
        self._reissued_at = t
        self.reissued += 1
        x, y, theta = self._pose['x'], self._pose['y'], self._pose['theta']
        if s.phase is m.Phase.DELIVERING:
            action, direction = m.Action.STOP, 0
            target = (s.package.location_x, s.package.location_y)
        else:
            target = ((s.package.location_x, s.package.location_y) if s.package else
                      (self._track.pickup.x, self._track.pickup.y))
            action, direction = m.plan(self._track, x, y, theta, *target)
        self._state = replace(s, seq=s.seq + 1)
        self.get_logger().warning(
            f'the AGV {"keeps moving at the house" if action is m.Action.STOP else "stands"} '
            f'in phase {s.phase.value} since t={self._unsettled_since:.1f} s: '
            f'{action.value} issued again at t={t:.1f} s')
        pid = s.package.id if s.package else m.NO_PACKAGE
        return m.Command(action, direction, target[0], target[1], pid, s.seq + 1)


def main(args: list[str] | None = None) -> None:
    run_node(DeliveryNode, args)
