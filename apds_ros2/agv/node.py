"""The AGV lifecycle node: adapts the course's sensor topics and the DS's /apds/cmd to the
AGV machine's inputs, and its outputs to the course's velocity topics. One reaction per tick.

Recovery (docs/reliability.md): /apds/cmd is latched, so a restarted AGV receives the last
command on subscribing, which the old AGV may have carried out already (a TURN_AROUND done
twice sends the vehicle the wrong way). A command from before this AGV took part in the run is
history, never executed: in lockstep, one received before it joined the barrier; in real
time, one stamped before its first reaction since activation. A restarted AGV stands until
the DS, seeing it stand on a leg, issues the leg's command again.
"""

from __future__ import annotations

import math

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_msgs.msg import Float64

from apds_interfaces.msg import AgvCommand, AgvState
from apds_ros2 import constants as c
from apds_ros2.agv import controllers
from apds_ros2.agv import machine as m
from apds_ros2.lockstep.join import JOIN_SETTLE_PARAMETER, join_when_settled
from apds_ros2.lockstep.participant import LockstepParticipant
from apds_ros2.node_support import declare, guarded, run_node
from apds_ros2.qos import qos_for

_ACTIONS = {AgvCommand.ACTION_STOP: 'stop', AgvCommand.ACTION_START: 'start',
            AgvCommand.ACTION_TURN_AROUND: 'turn_around'}


class AgvNode(LifecycleNode):
    """Keeps the vehicle on the track (spec's Fig. 2 machine), starting/stopping on command."""

    def __init__(self, **kwargs) -> None:
        super().__init__(c.AGV_NODE, **kwargs)
        self._lockstep = declare(self, 'lockstep', False,
                                 'React to the simulator\'s lockstep ticks instead of /time.')
        self._controller = declare(self, 'controller', 'spec',
                                   "'spec': the spec's Fig. 2 machine; 'tracker': the PD "
                                   'tracking controller of apds_ros2/agv/tracker.py')
        self._join_settle = declare(self, *JOIN_SETTLE_PARAMETER, low=0.0)
        self._p = dict(
            epsilon_1=declare(self, 'epsilon_1', c.EPSILON_1_FT,
                              'ft: a turn ends when |e| < epsilon_1', low=0.0),
            epsilon_2=declare(self, 'epsilon_2', c.EPSILON_2_FT,
                              'ft: a turn starts when |e| > epsilon_2', low=0.0),
            straight_speed=declare(self, 'straight_speed', c.STRAIGHT_SPEED_FTPS,
                                   'ft/s in straight; the ceiling of the turn speed', low=0.0),
            turn_rate=declare(self, 'turn_rate', c.TURN_RATE_RADPS,
                              'rad/s in left and right (spec: pi/16)', low=0.0),
            turn_clock=declare(self, 'turn_clock', 'state',
                               "t in 30/(1+e^-(t-5)): 'state' = since entering the turn, "
                               "'run' = since the run started"),
            turn_around_rate=declare(self, 'turn_around_rate', math.pi / 8,
                                     'rad/s while turning in place', low=0.0),
        )
        self._params: m.AgvParams | None = None
        self._state = m.initial_state()
        self._sense = {'x': 0.0, 'y': 0.0, 'theta': 0.0, 'e': 0.0}
        self._event: str | None = None
        self._sent: dict[str, float] = {}   # the velocity components last sent
        self._last_seq: int | None = None
        self._since: float | None = None    # sim time of the first reaction since activation
        self._early: AgvCommand | None = None   # real time: a command before that reaction
        self.ignored_history = 0            # latched commands not executed (recovery)
        self._gate: LockstepParticipant | None = None
        self._pubs: dict[str, object] = {}

    # --- lifecycle ------------------------------------------------------------------------
    @guarded
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        ctl = controllers.from_values(self._controller, self._p)
        self._react, self._params, self._initial = ctl.react, ctl.params, ctl.initial_state
        self._state = ctl.initial_state()
        for topic in (c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY):
            self._pubs[topic] = self.create_lifecycle_publisher(Float64, topic, qos_for(topic))
        self._pubs[c.AGV_STATE] = self.create_lifecycle_publisher(
            AgvState, c.AGV_STATE, qos_for(c.AGV_STATE))
        gate = LockstepParticipant(self, lockstep=self._lockstep, on_step=self._on_step)
        inputs = [gate.subscribe(Float64, topic, lambda msg, key=key: self._sensed(key, msg))
                  for topic, key in ((c.X_POSITION, 'x'), (c.Y_POSITION, 'y'),
                                     (c.ANGLE_POSITION, 'theta'), (c.DISPLACEMENT, 'e'))]
        inputs.append(gate.subscribe(AgvCommand, c.CMD, self._on_cmd))
        self._gate = gate
        join_when_settled(self, gate, inputs, self._join_settle)
        self.get_logger().info(f'configured ({self._controller} controller): {self._params}')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._sent = {}
        self._since = self._early = None
        self.get_logger().info('active: driving on command')
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        # The ECS holds the last command: leave the vehicle standing, not driving blind.
        self._state = self._initial()
        if self._gate is not None:
            for topic in (c.X_VELOCITY, c.Y_VELOCITY, c.ANGULAR_VELOCITY):
                self._gate.publish(self._pubs[topic], Float64(data=0.0))
                self._sent[topic] = 0.0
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
            self._sense[key] = value
        else:
            self.get_logger().warning(f'ignored non-finite {key} reading {value!r}')

    def _on_cmd(self, msg: AgvCommand) -> None:
        if msg.seq == self._last_seq:
            return
        self._last_seq = msg.seq
        gate = self._gate
        if gate is not None and gate.lockstep:
            history = not gate.joined
        elif self._since is None:         # real time, no reaction yet: judged at the first
            self._early = msg
            return
        else:
            history = msg.time < self._since - 1e-9
        if history:
            self.ignored_history += 1
            self.get_logger().info(f'command seq {msg.seq} ({msg.action}) is from before this '
                                   'AGV took part: not executed')
            return
        action = _ACTIONS.get(msg.action)
        if action is None:
            self.get_logger().error(f'ignored command with unknown action {msg.action}')
            return
        self._event = action

    # --- reaction -------------------------------------------------------------------------
    def _on_step(self, step: int, t: float) -> None:
        if self._params is None or not self._pubs[c.X_VELOCITY].is_activated:
            self._event = None
            return
        if self._since is None:
            self._since = t
            early, self._early = self._early, None
            if early is not None:
                self._last_seq = None
                self._on_cmd(early)
        event, self._event = self._event, None
        inp = m.AgvInputs(t=t, start=event == 'start', stop=event == 'stop',
                          turn_around=event == 'turn_around', **self._sense)
        before = self._state.mode
        self._state, out = self._react(self._state, inp, self._params)
        gate = self._gate
        # The ECS holds the last command until the next, as the course simulator does: send a
        # component only when it changes (in straight and at a stop, nothing changes).
        for topic, value in ((c.X_VELOCITY, out.x_velocity), (c.Y_VELOCITY, out.y_velocity),
                             (c.ANGULAR_VELOCITY, out.angular_velocity)):
            if self._sent.get(topic) != value:
                self._sent[topic] = value
                gate.publish(self._pubs[topic], Float64(data=value))
        if self._state.mode is not before:   # watchers want changes, not 10 Hz repeats
            gate.publish(self._pubs[c.AGV_STATE], AgvState(
                state=self._state.mode.value, x_velocity=out.x_velocity,
                y_velocity=out.y_velocity, angular_velocity=out.angular_velocity,
                displacement=self._sense['e'], time=t))


def main(args: list[str] | None = None) -> None:
    run_node(AgvNode, args)
