"""The APDS's part of the lifecycle manager: which SS is active, the FCFS/EDF switch with the
queue handed over, the checkpoints a respawned node is given, and the lockstep participation.

The simulator owns the algorithm: bring-up activates the SS that the latched /algorithm names,
and waits for it. In lockstep the simulator publishes /algorithm once before step 0, so the
manager has heard it before it joins (it joins once the system is up, so that step 0 finds
everything active); on a later change it withholds its ack until both SS nodes have finished
the step and the switch is complete, so the switch falls between two steps in every run. An
/algorithm value that apds_ros2.algorithm refuses is refused with its reason on /apds/events.

The latest checkpoints (the DS's /apds/ds/state, the active SS's ~/checkpoint) are kept here
because a latched sample dies with its writer; a respawned node is given its own before it is
activated, and in lockstep the step is held meanwhile.
"""

from __future__ import annotations

import time

from std_msgs.msg import String

from apds_interfaces.msg import DeliveryStatus, LockstepAck, SchedulerState, SimEvent
from apds_interfaces.srv import GetSchedulerState, SetDeliveryStatus, SetSchedulerState
from apds_ros2 import constants as c
from apds_ros2.algorithm import parse_algorithm
from apds_ros2.lockstep.participant import LockstepParticipant
from apds_ros2.manager.lifecycle import LifecycleManager, ManagerHooks
from apds_ros2.node_support import declare
from apds_ros2.qos import EVENT, STATE, qos_for

WAIT_LOG_PERIOD_S = 5.0   # how often bring-up says it still waits for /algorithm


def _status_topic(ds_name: str) -> str:
    """The status topic of DS ``ds_name`` (ds: /apds/ds/state; agv2/ds: /agv2/apds/ds/state)."""
    head = ds_name.rpartition('/')[0]
    return f'/{head}{c.DS_STATE}' if head else c.DS_STATE


class ApdsCoordinator(ManagerHooks):
    """The APDS's hooks of ``manager``: the active SS, the switch, checkpoints, lockstep."""

    def __init__(self, manager: LifecycleManager) -> None:
        self._m = m = manager
        self._lockstep: bool = declare(m, 'lockstep', False,
                                       'Take part in the simulator\'s lockstep barrier.')
        self._ss = {alg: name for alg, name in c.SS_NODE_FOR.items() if name in m.names}
        group = m.group
        self._snapshots = {
            name: (m.create_client(GetSchedulerState, c.under(name, c.SS_GET_STATE),
                                   callback_group=group),
                   m.create_client(SetSchedulerState, c.under(name, c.SS_SET_STATE),
                                   callback_group=group))
            for name in self._ss.values()}
        self.algorithm: str | None = None   # the one in force; None until bring-up knows it
        self.switches = 0
        self.refused_algorithms = 0
        self._wanted: str | None = None
        self._wanted_now = False        # /algorithm came in the step being reacted to
        self._acked: dict[str, int] = {}
        self._events = m.create_publisher(SimEvent, c.APDS_EVENTS, EVENT)
        self._ss_checkpoints: dict[str, SchedulerState] = {}
        # Every DS the manager manages (a fleet has one per vehicle, agv2/ds): its latest
        # status is its checkpoint, loaded into a restarted one.
        self._ds_names = [n for n in m.names if n.rsplit('/', 1)[-1] == c.DS_NODE]
        self._ds_checkpoints: dict[str, DeliveryStatus] = {}
        for name in self._ds_names:
            m.create_subscription(
                DeliveryStatus, _status_topic(name),
                lambda msg, name=name: self._ds_checkpoints.__setitem__(name, msg), STATE)
        for name in self._ss.values():
            m.create_subscription(
                SchedulerState, c.under(name, c.SS_CHECKPOINT),
                lambda msg, name=name: self._ss_checkpoints.__setitem__(name, msg), STATE)
        self._ds_restore = {
            name: m.create_client(SetDeliveryStatus, c.under(name, c.DS_LOAD_CHECKPOINT),
                                  callback_group=group) for name in self._ds_names}
        self._gate = LockstepParticipant(m, lockstep=self._lockstep, on_step=self._on_step,
                                         idle=self._idle)
        self._gate.subscribe(String, c.ALGORITHM, self._on_algorithm)
        if self._lockstep:
            m.create_subscription(LockstepAck, c.SS_READY, self._on_ss_ready,
                                  qos_for(c.SS_READY))

    @property
    def active_ss(self) -> str | None:
        return self._ss.get(self.algorithm) if self.algorithm else None

    # --- the hooks --------------------------------------------------------------------------
    async def before_activate(self, name: str) -> bool:
        """Before the first SS is activated, wait for the simulator's /algorithm."""
        if name not in self._ss.values() or self.algorithm is not None:
            return True
        while self._wanted is None:
            self._m.get_logger().info('waiting for the simulator to publish /algorithm',
                                      throttle_duration_sec=WAIT_LOG_PERIOD_S)
            await self._m.sleep(0.05)
        self.algorithm = self._wanted
        return True

    def stays_inactive(self, name: str) -> bool:
        """The SS not in use stays configured only."""
        return name in self._ss.values() and name != self.active_ss

    def on_up(self) -> None:
        self._gate.join()
        if not self._lockstep and self._wanted not in (None, self.algorithm):
            self._on_step(-1, 0.0)   # /algorithm changed during bring-up

    def recovery(self, started: bool) -> None:
        if self._lockstep:   # the world waits at the next step until the node is back
            (self._gate.hold if started else self._gate.release)()

    def summary(self) -> str:
        return f'{self.algorithm} scheduling' if self.algorithm else 'no algorithm yet'

    async def after_configure(self, name: str) -> str:
        """Load the node's last checkpoint into its fresh replacement (inactive)."""
        if name in self._ds_restore and name in self._ds_checkpoints:
            res = await self._m.call(self._ds_restore[name], SetDeliveryStatus.Request(
                status=self._ds_checkpoints[name]))
        elif name == self.active_ss and name in self._ss_checkpoints:
            res = await self._m.call(self._snapshots[name][1], SetSchedulerState.Request(
                state=self._ss_checkpoints[name]))
        else:
            return 'no checkpoint needed'
        if res is None or not res.success:
            self._m.get_logger().error(f'{name}: checkpoint not loaded '
                                       f'({res.message if res else "no answer"}); starting afresh')
            return 'checkpoint refused'
        return f'checkpoint: {res.message}'

    # --- the algorithm switch ---------------------------------------------------------------
    def _on_algorithm(self, msg: String) -> None:
        value, problem = parse_algorithm(msg.data)
        if problem is None and value not in self._ss:
            problem = f'no SS node for {value} here'
        if problem is not None:
            self.refused_algorithms += 1
            shown = msg.data if len(msg.data) <= 40 else msg.data[:37] + '...'
            reason = f'/algorithm {shown!r} refused: {problem}'
            self._m.get_logger().error(reason)
            self._events.publish(SimEvent(kind=SimEvent.KIND_REFUSED, topic=c.ALGORITHM,
                                          reason=reason, detail=self._m.get_name()))
            return
        self._wanted = value
        self._wanted_now = True
        if not self._lockstep:
            self._on_step(-1, 0.0)   # in real time there is no step to wait for

    def _idle(self) -> bool:
        """Lockstep: with no switch wanted and none under way a step without /algorithm
        changes nothing here, so the simulator need not wait for this node in it."""
        return not self._m.busy and self._wanted in (None, self.algorithm)

    def _on_ss_ready(self, ack: LockstepAck) -> None:
        self._acked[ack.node] = max(int(ack.step), self._acked.get(ack.node, -1))

    def _on_step(self, step: int, t: float) -> None:
        m = self._m
        wanted, now = self._wanted, self._wanted_now
        self._wanted_now = False
        if wanted is None or wanted == self.algorithm or m.busy or not m.active:
            return
        if any(m.is_lost(n) for n in self._ss.values()):
            return      # an SS is lost: switch once it is back (the heartbeat brings it)
        if self._lockstep:
            self._gate.hold()
        m.busy = True
        m.executor.create_task(self._switch(wanted, step, wait_for_ss=now))

    async def _switch(self, wanted: str, step: int, wait_for_ss: bool = True) -> None:
        """Hand the waiting packages over from the active SS to the ``wanted`` one. Normally
        this starts in the step /algorithm changed, and waits for both SS nodes to finish it;
        a switch put off (a node was being brought back) has no such step to wait for."""
        m = self._m
        log = m.get_logger()
        old, new = self._ss[self.algorithm], self._ss[wanted]
        try:
            if self._lockstep and wait_for_ss:
                # Let both SS nodes finish this step first, so the switch falls between steps.
                give_up = time.monotonic() + m.lost_after
                for name in (old, new):
                    while self._acked.get(f'/{name}', -1) < step:
                        if time.monotonic() > give_up:
                            m.found_lost(name, f'did not finish step {step}')
                            return
                        await m.sleep(0.001)
            for name in (old, new):   # a node that died since its ack would hang the switch
                if await m.state(name, quiet=True, timeout=m.lost_after) is None:
                    m.found_lost(name, 'does not answer')
                    return
            if not await m.bring(old, 'deactivate'):
                return
            got = await m.call(self._snapshots[old][0], GetSchedulerState.Request())
            if got is None:
                log.error(f'switch to {wanted}: no state from {old}; re-activating it')
                await m.bring(old, 'activate')
                return
            put = await m.call(self._snapshots[new][1],
                               SetSchedulerState.Request(state=got.state))
            if put is None or not put.success:
                log.error(f'switch to {wanted}: {new} refused the state '
                          f'({put.message if put else "no answer"}); re-activating {old}')
                await m.bring(old, 'activate')
                return
            if not await m.bring(new, 'activate'):
                await m.bring(old, 'activate')
                return
            self.algorithm = wanted
            self.switches += 1
            log.info(f'switched to {wanted} at t step {step}: {put.message}')
        finally:
            m.busy = False
            if self._lockstep:
                self._gate.release()
