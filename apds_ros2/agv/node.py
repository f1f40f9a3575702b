"""The AGV lifecycle node: adapts the course's sensor topics and the DS's /apds/cmd to the
AGV machine's inputs, and its outputs to the course's velocity topics. One reaction per tick.

Recovery (docs/reliability.md): /apds/cmd is latched, so a restarted AGV receives the last
command on subscribing; which commands are history and not carried out, agv/commands.py
decides.
"""

from __future__ import annotations

import math
import time

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from std_msgs.msg import Float64

from apds_interfaces.msg import AgvCommand, AgvState, FleetState
from apds_ros2 import constants as c
from apds_ros2 import latency_trace
from apds_ros2.agv import commands, controllers
from apds_ros2.agv import machine as m
from apds_ros2.fleet.traffic import DEFAULT_HEADWAY_FT, TrafficParams, holds
from apds_ros2.lifecycle_node import ApdsLifecycleNode
from apds_ros2.messages import command_from_msg
from apds_ros2.node_support import declare, guarded, run_node
from apds_ros2.track.geometry import default_track

_ACTIONS = {AgvCommand.ACTION_STOP: 'stop', AgvCommand.ACTION_START: 'start',
            AgvCommand.ACTION_TURN_AROUND: 'turn_around'}


class AgvNode(ApdsLifecycleNode):
    """Keeps the vehicle on the track (spec's Fig. 2 machine), starting/stopping on command."""

    def __init__(self, **kwargs) -> None:
        super().__init__(c.AGV_NODE, **kwargs)
        self.declare_vehicle()
        self._controller = declare(self, 'controller', 'spec',
                                   "'spec': the spec's Fig. 2 machine; 'tracker': the PD "
                                   'tracking controller of apds_ros2/agv/tracker.py')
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
        self._intake = commands.Intake()
        self.ignored_history = 0            # latched commands not executed (recovery)
        self._trace = latency_trace.from_parameter(self)   # opt-in: bench/bench_latency.py
        self._traffic = TrafficParams(headway=declare(
            self, 'headway', DEFAULT_HEADWAY_FT, "ft: a fleet's AGV stands while another is "
            'this close ahead (fleet/traffic.py)', low=0.0))
        self._hold = False                  # a fleet's traffic rule holds this AGV this step

    @property
    def mode(self) -> str:
        """The AGV machine's mode (an AgvState.STATE_* value)."""
        return self._state.mode.value

    # --- lifecycle ------------------------------------------------------------------------
    @guarded
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        ctl = controllers.from_values(self._controller, self._p)
        self._controller_now = ctl
        self._react, self._params, self._initial = ctl.react, ctl.params, ctl.initial_state
        self._track = default_track() if self.vehicle else None
        self._state = ctl.initial_state()
        self.lifecycle_publishers([(c.X_VELOCITY, Float64), (c.Y_VELOCITY, Float64),
                                   (c.ANGULAR_VELOCITY, Float64), (c.AGV_STATE, AgvState)])
        gate = self.make_gate(self._on_step)
        inputs = [gate.subscribe(Float64, self.topic(topic),
                                 lambda msg, key=key: self._sensed(key, msg))
                  for topic, key in ((c.X_POSITION, 'x'), (c.Y_POSITION, 'y'),
                                     (c.ANGLE_POSITION, 'theta'), (c.DISPLACEMENT, 'e'))]
        inputs.append(gate.subscribe(AgvCommand, self.topic(c.CMD), self._on_cmd))
        if self.vehicle:
            inputs.append(gate.subscribe(FleetState, c.FLEET_STATE, self._on_fleet))
        self.join_when_settled(inputs)
        self.get_logger().info(f'configured ({self._controller} controller): {self._params}')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._sent = {}
        self._intake = commands.activated(self._intake)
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

    # --- inputs ---------------------------------------------------------------------------
    def _sensed(self, key: str, msg: Float64) -> None:
        value = float(msg.data)
        if math.isfinite(value):
            self._sense[key] = value
        else:
            self.get_logger().warning(f'ignored non-finite {key} reading {value!r}')

    def _on_fleet(self, msg: FleetState) -> None:
        """Where every vehicle is: the traffic rule says whether this one waits."""
        places = list(zip(msg.x, msg.y, msg.theta, msg.s, strict=True))
        if len(places) >= self.vehicle:
            self._hold = holds(self._track, places, self._traffic)[self.vehicle - 1]

    def _on_cmd(self, msg: AgvCommand) -> None:
        self._take(command_from_msg(msg))

    def _take(self, cmd: commands.Command) -> None:
        gate = self._gate
        joined = gate.joined if gate is not None and gate.lockstep else None
        self._intake, verdict = commands.judge(self._intake, cmd, joined)
        if verdict is commands.Verdict.HISTORY:
            self.ignored_history += 1
            self.get_logger().info(f'command seq {cmd.seq} ({cmd.action}) is from before this '
                                   'AGV took part: not executed')
        if verdict is not commands.Verdict.EXECUTE:
            return
        action = _ACTIONS.get(cmd.action)
        if action is None:
            self.get_logger().error(f'ignored command with unknown action {cmd.action}')
            return
        self._event = action

    # --- reaction -------------------------------------------------------------------------
    def _on_step(self, step: int, t: float) -> None:
        if self._params is None or not self.active:
            self._event = None
            return
        trace = self._trace
        started = time.perf_counter_ns() if trace is not None else 0
        self._intake, early = commands.first_reaction(self._intake, t)
        if early is not None:
            self._take(early)
        event, self._event = self._event, None
        inp = m.AgvInputs(t=t, start=event == 'start', stop=event == 'stop',
                          turn_around=event == 'turn_around', hold=self._hold, **self._sense)
        before = self._state.mode
        self._state, out = self._controller_now.step(self._state, inp)
        gate = self._gate
        # The ECS holds the last command until the next, as the course simulator does: send a
        # component only when it changes (in straight and at a stop, nothing changes).
        sent = 0
        for topic, value in ((c.X_VELOCITY, out.x_velocity), (c.Y_VELOCITY, out.y_velocity),
                             (c.ANGULAR_VELOCITY, out.angular_velocity)):
            if self._sent.get(topic) != value:
                self._sent[topic] = value
                gate.publish(self._pubs[topic], Float64(data=value))
                sent += 1
        if trace is not None:   # the commands have left their publishers
            trace.write(latency_trace.COMMAND, started, t, inp.e, sent)
        if self._state.mode is not before:   # watchers want changes, not 10 Hz repeats
            gate.publish(self._pubs[c.AGV_STATE], AgvState(
                state=self._state.mode.value, x_velocity=out.x_velocity,
                y_velocity=out.y_velocity, angular_velocity=out.angular_velocity,
                displacement=self._sense['e'], time=t))


def main(args: list[str] | None = None) -> None:
    run_node(AgvNode, args)
