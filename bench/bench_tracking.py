"""How well each AGV controller does its job: one lap of the course track in each direction
against the speed limit, and how far it strays, over many slightly perturbed starts; then what
the controller does to Table 1's makespan and maximum lateness.

Controllers: the spec's Fig. 2 machine with either turn clock (t in 30/(1+e^-(t-5)) counted
from entering the turn, 'state', or from the start of the run, 'run'), and the PD tracker
(apds_ros2/agv/tracker.py).

A lap: the AGV starts at the pickup station, heading along the track (counter-clockwise on
screen, the start heading) or against it (clockwise, the start heading + pi), with start set
at t = 0; each control step (0.1 s) it reacts to the world's state and its command drives the
world over the step, exactly the lockstep graph's (and run_offline's) links. The lap ends when
the arc length travelled along the centreline reaches the track's length; its time is set
against the limit, length / 30 ft/s. Max |e| is the world's judge's (every physics substep).
Starts: the unperturbed one, then --starts seeded ones with the position moved up to
+-3 ft across the track and along it, and the heading turned up to +-3 degrees.

Table 1: run_offline (byte-identical to the ROS graph in lockstep) under FCFS and EDF with
each controller. --quick: the nominal start only, Table 1 under FCFS only and not with the
'run' clock.

    python bench/bench_tracking.py [--starts 20] [--seed 1] [--out out/bench] [--quick]
"""

from __future__ import annotations

import math
import random
import statistics
import sys
import time

from apds_ros2 import constants as c
from apds_ros2.agv import machine, tracker
from apds_ros2.ecs.world import World
from apds_ros2.system.offline import OfflineOptions, run_offline
from apds_ros2.tools.bench import (
    bench_args,
    figure,
    figures_table,
    fmt,
    load_now,
    markdown_table,
    measured,
    require_samples,
    write_result,
)
from apds_ros2.track.geometry import default_track

COMMAND = './apds bench tracking'
STEP = c.CONTROL_PERIOD_S
OFFSET_FT = 3.0
HEADING_DEG = 3.0
CONTROLLERS = {
    'spec, turn clock state': ('spec', 'state'),
    'spec, turn clock run': ('spec', 'run'),
    'tracker': ('tracker', 'state'),
}
TRACKER_LAP_TARGET = 1.15


def controller(name: str):
    kind, clock = CONTROLLERS[name]
    if kind == 'tracker':
        return tracker.react, tracker.TrackerParams(), tracker.initial_state()
    return machine.react, machine.AgvParams(turn_clock=clock), machine.initial_state()


def lap(name: str, pose: tuple[float, float, float], cap_s: float) -> dict:
    """One lap from ``pose``; the lap time is None when it did not close within ``cap_s``."""
    track = default_track()
    react, params, state = controller(name)
    world = World(track, pose=pose)
    travelled, last, k = 0.0, None, 0
    length = track.length
    while abs(travelled) < length and k * STEP < cap_s:
        state, out = react(state, machine.AgvInputs(
            t=k * STEP, x=world.x, y=world.y, theta=world.theta, e=world.e, start=k == 0),
            params)
        world.set_velocity(out.x_velocity, out.y_velocity, out.angular_velocity)
        k += 1
        world.advance(STEP, now=k * STEP)
        here = track.project(world.x, world.y, world.v1.hint).s
        if last is not None:
            travelled += (here - last + length / 2) % length - length / 2
        last = here
    closed = abs(travelled) >= length
    return {'lap_s': world.time if closed else None, 'travelled_ft': abs(travelled),
            'max_abs_e': world.max_abs_e, 'time_beyond_half_width': world.time_beyond_half_width,
            'time_beyond_off_track_limit': world.time_beyond_limit}


def starts(n: int, seed: int, reverse: bool) -> list[tuple[float, float, float]]:
    track = default_track()
    x0, y0 = track.pickup.x, track.pickup.y
    theta0 = track.start_heading + (math.pi if reverse else 0.0)
    rng = random.Random(seed * 2 + reverse)
    out = [(x0, y0, theta0)]
    for _ in range(n):
        out.append((x0 + rng.uniform(-OFFSET_FT, OFFSET_FT),
                    y0 + rng.uniform(-OFFSET_FT, OFFSET_FT),
                    theta0 + math.radians(rng.uniform(-HEADING_DEG, HEADING_DEG))))
    return out


def main(argv: list[str] | None = None) -> int:
    p = bench_args('tracking', __doc__.split('\n\n')[0], argv)
    p.add_argument('--starts', type=int, default=20, help='perturbed starts per direction')
    p.add_argument('--seed', type=int, default=1)
    args = p.parse_args(argv)
    n_starts = 0 if args.quick else args.starts
    algorithms = (c.FCFS,) if args.quick else c.ALGORITHMS
    every: list[dict] = []        # every lap and every Table 1 run, raw
    track = default_track()
    limit = track.length / c.STRAIGHT_SPEED_FTPS
    half = track.half_width
    cap = 12 * limit
    laps: dict[str, dict] = {}
    figures = []
    rows = []
    started = time.monotonic()
    for name in CONTROLLERS:
        for direction, reverse in (('ccw', False), ('cw', True)):
            runs = []
            for i, pose in enumerate(starts(n_starts, args.seed, reverse)):
                started_load = load_now()
                runs.append(lap(name, pose, cap))
                every.append(measured({'kind': 'lap', 'controller': name,
                                       'direction': direction, 'start': i, 'pose': pose,
                                       **runs[-1]}, started_load))
            times = [r['lap_s'] for r in runs if r['lap_s'] is not None]
            worst_e = max(r['max_abs_e'] for r in runs)
            beyond = sum(r['time_beyond_half_width'] > 0 for r in runs)
            entry = {'closed': len(times), 'starts': len(runs),
                     'nominal_lap_s': runs[0]['lap_s'], 'max_abs_e_ft': worst_e,
                     'lap_s': {'min': min(times, default=None),
                               'median': statistics.median(times) if times else None,
                               'max': max(times, default=None)},
                     'starts_beyond_half_width': beyond}
            laps[f'{name} {direction}'] = entry
            worst_lap = entry['lap_s']['max'] if len(times) == len(runs) else None
            ratio = None if worst_lap is None else worst_lap / limit
            rows.append([name, direction, f'{len(times)}/{len(runs)}',
                         fmt(runs[0]['lap_s']), fmt(entry['lap_s']['median']),
                         fmt(worst_lap), fmt(ratio, 2) + 'x' if ratio else 'not all closed',
                         fmt(worst_e, 2), f'{beyond}/{len(runs)}'])
            print(f'  {name:<24} {direction}: {len(times)}/{len(runs)} laps, median '
                  f'{fmt(entry["lap_s"]["median"])} s, worst {fmt(worst_lap)} s, max |e| '
                  f'{worst_e:.2f} ft ({time.monotonic() - started:.0f} s)', flush=True)
            is_tracker = name == 'tracker'
            shown = 'performance' if name in ('tracker', 'spec, turn clock state') else ''
            figures.append(figure(
                f'{name} controller, {direction}: worst lap / limit', ratio, 'x', COMMAND,
                target=f'<= {TRACKER_LAP_TARGET}' if is_tracker else '',
                met=(ratio is not None and ratio <= TRACKER_LAP_TARGET) if is_tracker else None,
                note=f'{len(times)} of {len(runs)} laps closed; limit {limit:.1f} s',
                readme=shown))
            figures.append(figure(
                f'{name} controller, {direction}: max |e| over {len(runs)} starts', worst_e,
                'ft', COMMAND, target=f'< half-width {half:.1f} ft' if is_tracker else '',
                met=worst_e < half if is_tracker else None,
                readme='performance' if is_tracker else ''))

    table1 = {}
    t1_rows = []
    for name, (kind, clock) in CONTROLLERS.items():
        if args.quick and clock == 'run':
            continue                # far off the track: ~20 CPU s per run
        for alg in algorithms:
            started_load = load_now()
            r = run_offline(OfflineOptions(algorithm=alg, controller=kind,
                                           agv=machine.AgvParams(turn_clock=clock)))
            require_samples(f'steps in the Table 1 {alg} run with {name}', r['steps'], 1)
            d = r['displacement']
            table1[f'{name} {alg}'] = {
                k: r[k] for k in ('makespan', 'max_lateness', 'latest_drop_off', 'complete',
                                  'delivered', 'requested')} | {
                'max_abs_e': d['max_abs'], 'time_beyond_half_width': d['time_beyond_half_width'],
                'off_track_events': d['off_track_events']}
            t = table1[f'{name} {alg}']
            every.append(measured({'kind': 'table1', 'controller': name, 'algorithm': alg,
                                   'steps': r['steps'], **t}, started_load))
            t1_rows.append([name, alg, f'{t["delivered"]}/{t["requested"]}', fmt(t['makespan']),
                            fmt(t['max_lateness']), fmt(t['max_abs_e'], 2),
                            fmt(t['time_beyond_half_width']), t['off_track_events']])
    planned = len(CONTROLLERS) * 2 * (n_starts + 1)
    require_samples('laps', sum(r['kind'] == 'lap' for r in every), planned)
    for alg in algorithms:
        spec, trk = table1[f'spec, turn clock state {alg}'], table1[f'tracker {alg}']
        if spec['makespan'] and trk['makespan']:
            figures.append(figure(f'Table 1 {alg}: makespan, tracker / spec', trk['makespan']
                                  / spec['makespan'], 'x', COMMAND, readme='performance',
                                  note=f'{trk["makespan"]:.1f} s against {spec["makespan"]:.1f} s'))
        figures.append(figure(f'Table 1 {alg}: max lateness with the tracker',
                              trk['max_lateness'], 's', COMMAND,
                              note=f'spec: {fmt(spec["max_lateness"])} s'))

    md = (f'## Tracking: one lap of the course track ({track.length:.0f} ft, half-width '
          f'{half:.1f} ft; limit {limit:.1f} s at 30 ft/s)\n\n'
          f'{n_starts} seeded starts per direction (+-{OFFSET_FT:g} ft, +-{HEADING_DEG:g} deg) '
          f'plus the nominal one; `{COMMAND}`.\n\n'
          + markdown_table(('controller', 'dir', 'laps closed', 'nominal lap s', 'median lap s',
                            'worst lap s', 'worst / limit', 'max abs(e) ft',
                            'starts beyond half-width'), rows)
          + '\n### Table 1 with each controller (run_offline, = the lockstep graph)\n\n'
          + markdown_table(('controller', 'alg', 'delivered', 'makespan s', 'max lateness s',
                            'max abs(e) ft', 's beyond half-width', 'off-track events'), t1_rows)
          + '\n' + figures_table(figures, 2))
    write_result(args.out, 'tracking', {
        'figures': figures, 'limit_s': limit, 'half_width_ft': half,
        'track_length_ft': track.length, 'starts_per_direction': n_starts + 1,
        'laps': laps, 'table1': table1, 'runs': every}, md)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
