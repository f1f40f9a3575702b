"""The lifecycle node every APDS machine runs in (AGV, both SS nodes, DS): what they share,
written once.

It owns the parameters every participant takes (``lockstep``, ``join_settle``), the lockstep
gate and its join once the inputs are settled, the publishers and services a node makes in
on_configure, ``active``, and the teardown on cleanup and shutdown. As in ros2/demos
lifecycle_py: entities are made in on_configure, on_activate/on_deactivate return super()'s
result (which (de)activates the lifecycle publishers), and cleanup destroys what configure
made, so a node can be configured again.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.publisher import Publisher
from rclpy.service import Service
from rclpy.subscription import Subscription

from apds_ros2 import constants as c
from apds_ros2.lockstep.join import JOIN_SETTLE_PARAMETER, join_when_settled
from apds_ros2.lockstep.participant import LockstepParticipant
from apds_ros2.node_support import declare, guarded
from apds_ros2.qos import qos_for


class ApdsLifecycleNode(LifecycleNode):
    """A lifecycle node taking part in the run through a lockstep gate."""

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self._lockstep = declare(self, 'lockstep', False,
                                 'React to the simulator\'s lockstep ticks instead of /time.')
        self._join_settle = declare(self, *JOIN_SETTLE_PARAMETER, low=0.0)
        self._gate: LockstepParticipant | None = None
        self._pubs: dict[str, Publisher] = {}      # lifecycle publishers, by topic
        self._first_pub: Publisher | None = None   # the first of them (``active`` asks it)
        self._plain: list[Publisher] = []          # publishers that speak while inactive
        self._made_services: list[Service] = []
        self.vehicle = 0        # a fleet vehicle's node (AGV, DS) sets it: see ``topic``

    def declare_vehicle(self) -> None:
        """The ``vehicle`` and ``vehicles`` parameters of a per-vehicle node (AGV, DS)."""
        self.vehicle = declare(self, 'vehicle', 0, "a fleet's vehicle this node drives (its "
                               "topics under /agv<k>, docs/fleet.md); 0: the course's one AGV",
                               low=0)
        self.vehicles = declare(self, 'vehicles', 1, 'how many vehicles the fleet has', low=1)

    def topic(self, name: str) -> str:
        """This node's name of topic ``name``: a fleet vehicle's own topics are under its
        namespace (constants.VEHICLE_TOPICS), the others shared."""
        return c.for_vehicle(name, self.vehicle) if name in c.VEHICLE_TOPICS else name

    # --- what on_configure makes --------------------------------------------------------------
    def make_gate(self, on_step: Callable[[int, float], None],
                  idle: Callable[[], bool] | None = None) -> LockstepParticipant:
        """The lockstep gate (or /time in real time) that calls ``on_step`` once per tick."""
        self._gate = LockstepParticipant(self, lockstep=self._lockstep, on_step=on_step,
                                         idle=idle)
        return self._gate

    def join_when_settled(self, inputs: Iterable[Subscription]) -> None:
        """Join the barrier once ``inputs`` have matched their writers (lockstep/join.py)."""
        join_when_settled(self, self._gate, inputs, self._join_settle)

    def lifecycle_publishers(self, topics: Iterable[tuple[str, Any]]) -> None:
        """One lifecycle publisher per (topic, type), with the topic's QoS; the first is the
        one ``active`` asks."""
        for topic, msg_type in topics:
            self._pubs[topic] = self.create_lifecycle_publisher(msg_type, self.topic(topic),
                                                                qos_for(topic))
            if self._first_pub is None:
                self._first_pub = self._pubs[topic]

    def plain_publisher(self, msg_type: Any, topic: str, qos: Any = None) -> Publisher:
        pub = self.create_publisher(msg_type, topic, qos if qos is not None else qos_for(topic))
        self._plain.append(pub)
        return pub

    def service(self, srv_type: Any, name: str, callback: Callable[[Any, Any], Any]) -> Service:
        srv = self.create_service(srv_type, name, callback)
        self._made_services.append(srv)
        return srv

    def answer_load(self, response: Any, load: Callable[[], str]) -> Any:
        """A state-loading service's answer: refused while active (the state is live) or when
        ``load`` raises ValueError (it must then leave the state as it was); else its word."""
        if self.active:
            response.success, response.message = False, 'refused: node is active'
            return response
        try:
            message = load()
        except ValueError as exc:
            response.success, response.message = False, f'refused: {exc}'
            return response
        response.success, response.message = True, message
        return response

    @property
    def active(self) -> bool:
        """Configured and active: the lifecycle publishers pass messages on."""
        first = self._first_pub
        return first is not None and first.is_activated

    # --- teardown ---------------------------------------------------------------------------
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
        for srv in self._made_services:
            self.destroy_service(srv)
        for pub in (*self._pubs.values(), *self._plain):
            self.destroy_publisher(pub)
        self._made_services, self._plain = [], []
        self._pubs.clear()
        self._first_pub = None
