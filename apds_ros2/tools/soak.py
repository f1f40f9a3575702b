"""Soak the APDS with random packages and audit the package books at every step.

Each package requested must end up delivered exactly once. At every step of the run the
audit (``soak_books.Audit``) balances the books kept from the simulator's own decisions (its
events: arrived, picked up, delivered) against what the world holds at that step:

    requested = delivered + waiting in the queue + on the AGV

the queue exactly the packages requested and not delivered, the AGV carrying exactly the
package picked up and not yet delivered, no package delivered twice, no step left out. At the
end every package is delivered, once. The SS in force is noted at every step, so the switches
reported as performed are the changes of the algorithm actually in force, beside the planned.

    ./apds soak --packages 1000                 # offline (the pure composition)
    ./apds soak --ros --packages 60             # the real ROS graph, lockstep
    ./apds soak --ros --packages 60 --kill-every 300 --switch-every 50

Offline, the soak steps the pure composition (``apds_ros2.system.composition``, what
``run_offline`` runs: the same World and machines the nodes run, wired as the lockstep graph)
with a World that keeps the books, and audits after every step. Over ROS
(``soak_ros``), an auditor node takes part in the lockstep barrier and audits at every tick
what the simulator published up to it (/ecs/events, /request) and what its world holds;
``--kill-every`` crashes an APDS node in turn (agv, the active SS, the idle SS, ds) every so
many simulated seconds, and the lifecycle manager must bring it back. ``--ros`` runs the same
workload offline as well and compares the two, package by package (pickup and drop-off times,
delivery order, lateness), the makespan and the switches: in lockstep with no faults they must
be equal. The figures go to DIR/soak_offline.json or DIR/soak_ros.json (``--out``, through
the bench frame's ``write_result``). Exit status 0 when every audit held, every package was
delivered once and, with no faults, the ROS run equals the offline one.
"""

from __future__ import annotations

import json
import random
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.agv import controllers
from apds_ros2.ecs import world as w
from apds_ros2.tools.bench import figure, figures_table, load_now, measured, write_result
from apds_ros2.tools.options import (
    at_least,
    command_parser,
    exit_guarded,
    kills,
    non_negative,
    output_file,
    output_folder,
    positive,
    scenario_argument,
)
from apds_ros2.tools.soak_books import Audit, AuditError, first_difference
from apds_ros2.tools.soak_ros import Faults, run_ros

__all__ = ['Audit', 'AuditError', 'Faults', 'audit_offline', 'make_scenario', 'run_ros',
           'soak_offline', 'soak_ros']

DEFAULT_OUT = Path('out') / 'soak'

HOUSES = (1, 2, 3)


def make_scenario(packages: int, seed: int = 1, mean_gap: float = 60.0,
                  switch_every: float = 0.0, name: str = 'soak') -> dict[str, Any]:
    """A scenario of ``packages`` random requests: Poisson arrivals every ``mean_gap`` s on
    average, a random house, delivery_time 0..6 s, a deadline 50..2000 s after arrival; and,
    with ``switch_every``, an FCFS/EDF switch that often until the last arrival."""
    rng = random.Random(seed)
    t, requests = 1.0, []
    for _ in range(packages):
        t += rng.expovariate(1.0 / mean_gap)
        at = round(t, 1)
        requests.append({'at': at, 'house': rng.choice(HOUSES),
                         'delivery_time': rng.randint(0, 6),
                         'deadline': round(at + rng.randint(50, 2000), 1)})
    switches = []
    if switch_every > 0:
        k, at = 0, switch_every
        while at < t:
            switches.append({'at': round(at, 1), 'algorithm': c.EDF if k % 2 == 0 else c.FCFS})
            k, at = k + 1, at + switch_every
    # Generous: the spec's AGV needs ~90 s a package at worst; the run ends when all are in.
    return {'name': name, 'algorithm': c.FCFS, 'requests': requests, 'switches': switches,
            'end': {'all_delivered': True, 'max_time': round(t + 200.0 * packages + 1000.0)}}


# --- offline: the pure composition, with a World that keeps the books ---------------------
class AuditedWorld(w.World):
    """A World that keeps the books from its own decisions; ``books(step)`` balances them
    against the queue and the load it holds (the soak calls it after every step)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.audit = Audit()
        self._seen_events = 0

    def books(self, step: int) -> None:
        new = self.events[self._seen_events:]
        self._seen_events = len(self.events)
        for ev in new:
            self.audit.take(ev.kind, ev.package_id)
        self.audit.check(step, {p.id for p in self.queue}, self.carried)


def audit_offline(scenario: dict[str, Any], controller: str = controllers.SPEC,
                  substeps: int = 1, world: type[AuditedWorld] = AuditedWorld
                  ) -> dict[str, Any]:
    """One run of ``scenario`` on the pure composition, audited after every step (AuditError
    if the books do not balance): the books, the results, wall and CPU seconds. ``substeps``
    only changes how finely e(t) is judged (the end point of a step does not depend on it), so
    1 is the default here, for speed; ``world`` is for tests that hand the audit a broken one."""
    from apds_ros2.system.composition import Composition, OfflineOptions
    comp = Composition(OfflineOptions(scenario=scenario, controller=controller,
                                      substeps=substeps), world=world)
    audited = comp.world
    assert isinstance(audited, AuditedWorld)
    t0, cpu0 = time.monotonic(), time.process_time()
    going = True
    while going:
        k, in_force = comp.k, comp.active      # the SS that reacts at step k
        going = comp.step()
        audited.books(k)
        audited.audit.note_in_force(k, in_force)
    return {'audit': audited.audit, 'results': comp.results(),
            'wall_s': time.monotonic() - t0, 'cpu_s': time.process_time() - cpu0}


def soak_offline(packages: int, seed: int = 1, mean_gap: float = 60.0,
                 switch_every: float = 0.0, controller: str = controllers.SPEC,
                 substeps: int = 1) -> dict[str, Any]:
    """The soak on the pure composition: its figures (AuditError if an audit fails)."""
    scenario = make_scenario(packages, seed, mean_gap, switch_every)
    return summary('offline', audit_offline(scenario, controller, substeps), scenario)


# --- over ROS, and the offline twin ---------------------------------------------------------
def soak_ros(packages: int, seed: int = 1, mean_gap: float = 60.0, switch_every: float = 0.0,
             faults: Faults | None = None, timeout: float = 7200.0,
             controller: str = controllers.SPEC) -> dict[str, Any]:
    """The soak over the real ROS graph, compared with the same workload offline."""
    out = ros_against_offline(make_scenario(packages, seed, mean_gap, switch_every), faults,
                              timeout, controller)
    out.pop('results')
    return out


def ros_against_offline(scenario: dict[str, Any], faults: Faults | None = None,
                        timeout: float = 7200.0, controller: str = controllers.SPEC,
                        context: Any = None) -> dict[str, Any]:
    """``scenario`` audited over ROS (in ``context``, or one of its own) and offline; the ROS
    figures, the offline ones under 'offline', where the two runs first differ
    (``first_difference``, None if nowhere), and the simulator's 'results'."""
    faults = faults or Faults()
    ros = run_ros(scenario, faults, timeout, context=context, controller=controller)
    out = {**summary('ros', ros, scenario),
           **{k: v for k, v in ros.items() if k not in ('audit', 'wall_s', 'cpu_s')}}
    offline = audit_offline(scenario, controller)
    out['offline'] = summary('offline', offline, scenario)
    diff = first_difference(
        {**ros['results'], 'switch_steps': out['switch_steps']},
        {**offline['results'], 'switch_steps': out['offline']['switch_steps']})
    out['equal_to_offline'], out['first_difference'] = diff is None, diff
    out['faults'] = faults.any          # with faults the runs may differ, and should
    return out


def summary(where: str, run: dict[str, Any], scenario: dict[str, Any]) -> dict[str, Any]:
    """The figures of one audited run (``audit_offline``/``run_ros``); AuditError unless every
    package was delivered exactly once and every step audited."""
    results = run['results']
    books = run['audit'].final(len(scenario.get('requests', [])), results['steps'])
    ids = [e['package_id'] for e in results['events'] if e['kind'] == w.DELIVERED]
    if sorted(ids) != sorted(p['id'] for p in results['packages']) or not results['complete']:
        raise AuditError('the results do not show every package delivered exactly once')
    return {'where': where, **books, 'switches_planned': len(scenario.get('switches', [])),
            'steps': results['steps'], 'sim_time_s': results['time'],
            'makespan_s': results['makespan'], 'max_lateness_s': results['max_lateness'],
            'refusals': results['refusals'], 'wall_s': round(run['wall_s'], 1),
            'cpu_s': round(run['cpu_s'], 1)}


def figures(out: dict[str, Any], command: str) -> list[dict[str, Any]]:
    """The soak's figures, each marked for README's reliability table."""
    where = 'over ROS' if out['where'] == 'ros' else 'offline'
    presses = out.get('button_presses', 0)
    rows = [
        ('packages requested', out['requested'], '', None),
        ('packages delivered', out['delivered'], '= requested',
         out['delivered'] == out['requested']),
        ('packages lost', out['lost'], '0', out['lost'] == 0),
        ('packages delivered twice', out['duplicates'], '0', out['duplicates'] == 0),
        ('steps', out['steps'], '', None),
        ('steps audited', out['steps_audited'], '= steps', out['steps_audited'] == out['steps']),
        ('switches planned', out['switches_planned'], '', None),
        ('switches performed', out['switches_performed'], '' if presses else '= planned',
         None if presses else out['switches_performed'] == out['switches_planned'])]
    if 'equal_to_offline' in out:
        faults = out['faults']
        rows.append(('equal to the offline run (per package, makespan, switches)',
                     out['equal_to_offline'], '' if faults else 'equal',
                     None if faults else out['equal_to_offline']))
    figs = []
    for name, value, target, met in rows:
        f = figure(f'soak {where}: {name}', value, '', command, target=target, met=met)
        f['readme'] = 'reliability'
        figs.append(f)
    return figs


def report(out: dict[str, Any], command: str, dest: Path, load_at_start: float) -> None:
    """DIR/soak_<where>.json and .md through the bench frame."""
    name = f'soak_{out["where"]}'
    figs = figures(out, command)
    md = f'## Soak {"over ROS" if out["where"] == "ros" else "offline"}: `{command}`\n\n'
    md += figures_table(figs, 0)
    if out.get('first_difference'):
        md += f'\nFirst difference from the offline run: {out["first_difference"]}\n'
    write_result(dest, name, {'command': command, 'figures': figs,
                             'runs': [measured(out, load_at_start)]}, md)


def main(argv: list[str] | None = None, prog: str = 'python -m apds_ros2.tools.soak') -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = command_parser(prog, __doc__.split('\n\n')[0])
    p.add_argument('--packages', type=at_least(1), default=1000)
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--gap', type=positive, default=60.0, help='mean s between arrivals')
    p.add_argument('--switch-every', type=non_negative, default=0.0,
                   help='s between FCFS/EDF switches (0: none)')
    p.add_argument('--ros', action='store_true',
                   help='over the real ROS graph (lockstep), compared with the offline run')
    p.add_argument('--scenario', type=scenario_argument, default=None,
                   help='run this scenario (a shipped one or a JSON or YAML file) instead of '
                        'random packages')
    p.add_argument('--kill', type=kills, default=[],
                   help='--ros: crash nodes at these simulated times, e.g. 30:ds,75:active_ss')
    p.add_argument('--kill-every', type=non_negative, default=0.0,
                   help='--ros: crash agv, the active SS, the idle SS, ds in turn, every so '
                        'many simulated s (0: none)')
    p.add_argument('--press-every', type=non_negative, default=0.0,
                   help='--ros: press Set EDF / Set FIFO (/ecs/set_edf, /ecs/set_fcfs) in turn '
                        'every so many simulated s (0: none)')
    p.add_argument('--controller', default=controllers.SPEC, choices=controllers.NAMES,
                   help='the AGV controller (docs/agv.md)')
    p.add_argument('--out', type=output_folder, default=DEFAULT_OUT,
                   help=f'write soak_offline.json / soak_ros.json (and .md) here '
                        f'(default {DEFAULT_OUT})')
    p.add_argument('--json', type=output_file, default='',
                   help="also write the run's figures here, flat")
    a = p.parse_args(argv)
    faults = Faults(kills=a.kill, kill_every=a.kill_every, press_every=a.press_every)
    if faults.any and not a.ros:
        p.error('--kill, --kill-every and --press-every need --ros')
    scenario = make_scenario(a.packages, a.seed, a.gap, a.switch_every)
    if a.scenario:
        import yaml

        from apds_ros2.ecs.scenario import ScenarioError, check_against_track, load_scenario
        from apds_ros2.track.geometry import default_track
        try:
            check_against_track(load_scenario(a.scenario), default_track())
        except ScenarioError as exc:
            p.error(f'argument --scenario: {exc}')
        scenario = yaml.safe_load(Path(a.scenario).read_text())
    if a.ros and (faults.kills or faults.kill_every):
        from apds_ros2.system.bringup import enable_late_joiners
        enable_late_joiners()     # before the first DDS participant: respawns late in a run
    command = f'{prog} {shlex.join(argv)}'.strip()
    load_at_start = load_now()
    try:
        if a.ros:
            out = ros_against_offline(scenario, faults, controller=a.controller)
            out.pop('results')                        # the trace: the figures are enough
        else:
            out = summary('offline', audit_offline(scenario, a.controller), scenario)
    except AuditError as exc:
        print(f'soak FAILED: {exc}', file=sys.stderr)
        return 1
    report(out, command, a.out, load_at_start)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + '\n')
    if a.ros and not out['equal_to_offline'] and not faults.any:
        print(f'soak FAILED: the ROS run differs from the offline run: '
              f'{out["first_difference"]}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    exit_guarded(main, 'python -m apds_ros2.tools.soak')
