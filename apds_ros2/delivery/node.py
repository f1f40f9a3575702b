"""The delivery-service lifecycle node: adapts pose, /apds/selected and /request to the DS
machine's inputs, and its outputs to /apds/cmd, /pickup, /delivered and /apds/available.
"""

from __future__ import annotations

import math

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
from apds_ros2 import constants as c
from apds_ros2.delivery import machine as m
from apds_ros2.lockstep.participant import LockstepParticipant
from apds_ros2.node_support import declare, guarded, run_node
from apds_ros2.qos import qos_for
from apds_ros2.scheduler.node import package_from_msg, valid_package
from apds_ros2.track.geometry import CCW, CW, Track, default_track, load_track

_ACTION = {m.Action.STOP: AgvCommand.ACTION_STOP, m.Action.START: AgvCommand.ACTION_START,
           m.Action.TURN_AROUND: AgvCommand.ACTION_TURN_AROUND}
_DIRECTION = {CCW: AgvCommand.DIRECTION_CCW, CW: AgvCommand.DIRECTION_CW, 0: 0}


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
        self._track: Track | None = None
        self._state = m.DsState()
        self._pose = {'x': math.nan, 'y': math.nan, 'theta': math.nan}
        self._selection = None
        self._queue_ids: frozenset[int] | None = None
        self._gate: LockstepParticipant | None = None
        self._pubs: dict[str, object] = {}

    # --- lifecycle ------------------------------------------------------------------------
    @guarded
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._track = load_track(self._track_file) if self._track_file else default_track()
        self._state = m.DsState()
        for topic, mtype in ((c.CMD, AgvCommand), (c.PICKUP, PickupRequest),
                             (c.DELIVERED, DeliveryReport), (c.AVAILABLE, Availability),
                             (c.DS_STATE, DeliveryStatus)):
            self._pubs[topic] = self.create_lifecycle_publisher(mtype, topic, qos_for(topic))
        gate = LockstepParticipant(self, lockstep=self._lockstep, on_step=self._on_step)
        for topic, key in ((c.X_POSITION, 'x'), (c.Y_POSITION, 'y'),
                           (c.ANGLE_POSITION, 'theta')):
            gate.subscribe(Float64, topic, lambda msg, key=key: self._sensed(key, msg))
        gate.subscribe(Selection, c.SELECTED, self._on_selection)
        gate.subscribe(PackageQueue, c.REQUEST, self._on_queue)
        gate.join()
        self._gate = gate
        self.get_logger().info(f'configured on track {self._track.name!r} '
                               f'({self._track.length:.0f} ft)')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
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

    # --- inputs ---------------------------------------------------------------------------
    def _sensed(self, key: str, msg: Float64) -> None:
        value = float(msg.data)
        if math.isfinite(value):
            self._pose[key] = value

    def _on_selection(self, msg: Selection) -> None:
        reason = valid_package(msg.package)
        if reason is not None:
            self.get_logger().error(f'ignored selection of package {msg.package.id}: {reason}')
            return
        if self._selection is not None:
            self.get_logger().error('two selections in one tick; the second waits for the next')
        self._selection = package_from_msg(msg.package)

    def _on_queue(self, msg: PackageQueue) -> None:
        self._queue_ids = frozenset(int(p.id) for p in msg.packages)

    # --- reaction -------------------------------------------------------------------------
    def _on_step(self, step: int, t: float) -> None:
        pubs = self._pubs
        if self._track is None or not pubs[c.CMD].is_activated:
            return
        if any(math.isnan(v) for v in self._pose.values()):
            return   # no pose from the ECS yet
        inp = m.DsInputs(t=t, selection=self._selection, queue_ids=self._queue_ids, **self._pose)
        self._selection, self._queue_ids = None, None
        before = self._state
        self._state, out = m.react(before, inp, self._track, self._params)
        gate, s, log = self._gate, self._state, self.get_logger()
        if out.problem:
            log.error(out.problem)
        if out.pickup is not None:
            gate.publish(pubs[c.PICKUP], PickupRequest(id=out.pickup, time=t))
            log.info(f'picking up package {out.pickup} at t={t:.1f} s')
        if out.delivered is not None:
            pid, when = out.delivered
            gate.publish(pubs[c.DELIVERED], DeliveryReport(id=pid, time=when))
            log.info(f'delivered package {pid} at t={when:.1f} s')
        if out.cmd is not None:
            k = out.cmd
            gate.publish(pubs[c.CMD], AgvCommand(
                action=_ACTION[k.action], direction=_DIRECTION[k.direction],
                target_x=k.target_x, target_y=k.target_y, package_id=k.package_id,
                seq=k.seq, time=t))
        if out.available is not None:
            gate.publish(pubs[c.AVAILABLE], Availability(
                available=out.available, last_delivered_id=s.last_delivered_id, time=t))
        if s.phase is not before.phase or out.available is not None:
            gate.publish(pubs[c.DS_STATE], DeliveryStatus(
                phase=s.phase.value,
                package_id=s.package.id if s.package else m.NO_PACKAGE,
                delivered_count=s.delivered_count, time=t))


def main(args: list[str] | None = None) -> None:
    run_node(DeliveryNode, args)
