"""The service-time model's calibration and verification (docs/scheduling.md): the legs of a
run read back from the composition's records, the table model's constants measured from
seeded runs, and the command line that prints both against the simulated Table 1.

    python -m apds_ros2.analysis.calibration calibrate    # the CALIBRATED_* constants
    python -m apds_ros2.analysis.calibration verify       # both models against Table 1

Apart from apds_ros2/analysis/service.py (the models) because only these commands and their
tests need it; ``python -m apds_ros2.analysis.service`` runs the same command line.
"""

from __future__ import annotations

import argparse
import multiprocessing
import random
import statistics
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from apds_ros2 import constants as c
from apds_ros2.analysis import service as sv
from apds_ros2.system.composition import Composition, OfflineOptions
from apds_ros2.track.geometry import CCW, CW


@dataclass(frozen=True)
class LegRecord:
    """One leg of a simulated run, from the records of the ECS and the composition."""

    id: int
    side: int             # sv.START, or the way the AGV came back to the station before
    house: int
    way: int              # the way the DS went to the house
    turned_out: bool      # it turned around at the station first
    out: float            # pickup -> standing at the house
    back_way: int | None  # the way it came back
    turned_back: bool | None
    back: float | None    # drop-off -> available (None after the last leg of a run)
    pickup_lag: float     # pickup - max(available, arrival) as the links predict it
    waited: bool          # the package was there before the AGV was available


def leg_records(comp: Composition) -> list[LegRecord]:
    """Read each leg of a finished Composition run."""
    packages = comp.world.packages
    picked = sorted((p for p in packages.values() if p.picked_up is not None),
                    key=lambda p: p.picked_up)
    out_cmds = {pid: (action, way) for _, action, way, pid in comp.commands if pid != 0
                and action != 'stop'}
    returns = [(k, action, way) for k, action, way, pid in comp.commands
               if pid == 0 and action != 'stop']
    avail = sorted(comp.available_ticks)
    records, side, last_avail = [], sv.START, 0
    for p in picked:
        action, way = out_cmds[p.id]
        drop_k = round(p.dropped_off / sv.STEP)
        ret = next(((k, a, w) for k, a, w in returns if k >= drop_k), None)
        back_k = next((k for k in avail if k > drop_k), None)
        waited = sv.tick_of(p.arrival) <= last_avail + 1
        expected = max(last_avail * sv.STEP + sv.LAG_AVAILABLE, p.arrival + sv.LAG_ARRIVAL)
        records.append(LegRecord(
            id=p.id, side=side, house=p.house, way=way, turned_out=action == 'turn_around',
            out=sv._q(p.dropped_off - sv.wait_ticks(p.delivery_time) * sv.STEP - p.picked_up),
            back_way=None if ret is None else ret[2],
            turned_back=None if ret is None else ret[1] == 'turn_around',
            back=None if back_k is None else sv._q(back_k * sv.STEP - p.dropped_off),
            pickup_lag=sv._q(p.picked_up - expected), waited=waited))
        if ret is not None:
            side = ret[2]
        if back_k is not None:
            last_avail = back_k
    return records


def calibration_scenario(seed: int, packages: int = 8,
                         houses: Sequence[int] = (1, 2, 3)) -> dict[str, Any]:
    """Packages all released at t = 0: uniform houses, delivery times 1..6 s."""
    rng = random.Random(seed)
    return {'name': f'calibration-{seed}', 'algorithm': c.FCFS,
            'end': {'all_delivered': True, 'max_time': 20_000},
            'requests': [{'at': 0, 'house': rng.choice(list(houses)),
                          'delivery_time': rng.randint(1, 6), 'deadline': 1000}
                         for _ in range(packages)]}


def _calibration_run(args: tuple[int, int]) -> list[LegRecord]:
    seed, packages = args
    comp = Composition(OfflineOptions(scenario=calibration_scenario(seed, packages)))
    comp.run()
    return leg_records(comp)


def calibrate(runs: int = 24, packages: int = 8, seed: int = 1000,
              jobs: int = 1) -> tuple[sv.TableModel, dict[str, Any]]:
    """The table model from ``runs`` seeded calibration runs; also per-key statistics."""
    work = [(seed + i, packages) for i in range(runs)]
    if jobs > 1:
        with multiprocessing.get_context('fork').Pool(jobs) as pool:
            batches = pool.map(_calibration_run, work)
    else:
        batches = [_calibration_run(w) for w in work]
    records = [r for batch in batches for r in batch]
    outs: dict[tuple[int, int], list[float]] = {}
    backs: dict[tuple[int, int], list[float]] = {}
    ways: dict[tuple[int, int], set[int]] = {}
    rets: dict[tuple[int, int], set[int]] = {}
    for r in records:
        outs.setdefault((r.side, r.house), []).append(r.out)
        ways.setdefault((r.side, r.house), set()).add(r.way)
        if r.back is not None:
            backs.setdefault((r.way, r.house), []).append(r.back)
            rets.setdefault((r.way, r.house), set()).add(r.back_way)

    def stats(values: list[float]) -> dict[str, float]:
        return {'n': len(values), 'mean': round(statistics.fmean(values), 2),
                'sd': round(statistics.pstdev(values), 2), 'min': min(values),
                'max': max(values)}

    ambiguous = {k: sorted(v) for k, v in {**ways, **rets}.items() if len(v) > 1}
    direction, return_direction = sv.rule_directions()
    # Where the DS did other than its rule predicts from the stop points (the model's keys).
    unlike = sorted({(k, w) for k, v in ways.items() for w in v if w != direction[k]}
                    | {(k, w) for k, v in rets.items() for w in v if w != return_direction[k]})
    model = sv.TableModel(out={k: stats(v)['mean'] for k, v in sorted(outs.items())},
                          back={k: stats(v)['mean'] for k, v in sorted(backs.items())},
                          direction=direction, return_direction=return_direction)
    lags = sorted({r.pickup_lag for r in records})
    info = {'legs': len(records), 'runs': runs, 'packages': packages, 'seed': seed,
            'out': {k: stats(v) for k, v in sorted(outs.items())},
            'back': {k: stats(v) for k, v in sorted(backs.items())},
            'turned_out': {k: sorted({r.turned_out for r in records
                                      if (r.side, r.house) == k}) for k in sorted(outs)},
            'turned_back': {k: sorted({r.turned_back for r in records
                                       if (r.way, r.house) == k and r.back is not None})
                            for k in sorted(backs)},
            'ambiguous_directions': ambiguous, 'unlike_the_rule': unlike,
            'pickup_lag_residuals': lags}
    return model, info


# --- command line ----------------------------------------------------------------------------
def _fmt_key(key: tuple[int, int]) -> str:
    return f'{sv.SIDE_NAMES[key[0]]:>5} h{key[1]}'


def main(argv: Sequence[str] | None = None, prog: str = 'python -m apds_ros2.analysis.calibration'
         ) -> int:
    """``calibrate`` prints the table model's constants; ``verify`` replays Table 1."""
    p = argparse.ArgumentParser(prog=prog, description=(
        'The service-time model of docs/scheduling.md. "calibrate" runs seeded FCFS runs '
        'of packages released at t = 0 and prints the per-(side, house) means that '
        'CALIBRATED_* hold; "verify" replays the FCFS and EDF orders of Table 1 through the '
        'table and the exact (pose) model and prints predicted minus simulated drop-offs.'))
    p.add_argument('what', choices=('calibrate', 'verify'))
    p.add_argument('--runs', type=int, default=24, help='calibration runs (default 24)')
    p.add_argument('--packages', type=int, default=8, help='packages per run (default 8)')
    p.add_argument('--seed', type=int, default=1000, help='first calibration seed (1000)')
    p.add_argument('--jobs', type=int, default=2, help='processes (default 2)')
    args = p.parse_args(argv)
    if args.what == 'calibrate':
        model, info = calibrate(args.runs, args.packages, args.seed, args.jobs)
        print(f'{info["legs"]} legs from {args.runs} runs x {args.packages} packages '
              f'(seeds {args.seed}..{args.seed + args.runs - 1})')
        print('out: pickup -> standing at the house, by (side, house)')
        for k, s in info['out'].items():
            print(f'  {_fmt_key(k)}: way {sv.SIDE_NAMES[model.direction[k]]:>3}, turned '
                  f'{info["turned_out"][k]}, n {s["n"]:3d}  mean {s["mean"]:6.2f}  '
                  f'sd {s["sd"]:5.2f}  min {s["min"]:6.1f}  max {s["max"]:6.1f}')
        print('back: drop-off -> available, by (way to the house, house)')
        for k, s in info['back'].items():
            print(f'  {_fmt_key(k)}: back {sv.SIDE_NAMES[model.return_direction[k]]:>3}, turned '
                  f'{info["turned_back"][k]}, n {s["n"]:3d}  mean {s["mean"]:6.2f}  '
                  f'sd {s["sd"]:5.2f}  min {s["min"]:6.1f}  max {s["max"]:6.1f}')
        print(f'directions seen both ways: {info["ambiguous_directions"] or "none"}; '
              f'unlike the rule: {info["unlike_the_rule"] or "none"}')
        print(f'pickup lag sv.residuals (pickup - max(available + {sv.LAG_AVAILABLE:g}, '
              f'arrival + {sv.LAG_ARRIVAL:g})): {info["pickup_lag_residuals"]}')
        names = {sv.START: 'sv.START', CCW: 'CCW', CW: 'CW'}
        print('CALIBRATED_OUT =', {f'({names[a]}, {h})': v for (a, h), v in model.out.items()})
        print('CALIBRATED_BACK =', {f'({names[a]}, {h})': v for (a, h), v in model.back.items()})
        return 0
    by_alg = sv.table1_results()
    table = sv.calibrated_model()
    for alg in by_alg:
        comp = Composition(OfflineOptions(algorithm=alg))
        comp.run()
        print(f'Table 1 {alg}, the legs as simulated (table model in brackets):')
        for r in leg_records(comp):
            back = '' if r.back is None else (
                f'  back {r.back:5.1f} ({table.back[(r.way, r.house)]:5.1f}) '
                f'{sv.SIDE_NAMES[r.back_way]}{" after a turn-around" if r.turned_back else ""}')
            print(f'  id {r.id} house {r.house} from {sv.SIDE_NAMES[r.side]:>5}: out {r.out:5.1f} '
                  f'({table.out[(r.side, r.house)]:5.1f}) {sv.SIDE_NAMES[r.way]}'
                  f'{" after a turn-around" if r.turned_out else ""}{back}')
    for model in (table, sv.PoseModel()):
        for alg, results in by_alg.items():
            r = sv.residuals(model, results)
            print(f'{model.name} model, Table 1 {alg} order {r["order"]}:')
            for row in r['packages']:
                print(f'  id {row["id"]} house {row["house"]}: drop predicted '
                      f'{row["drop_predicted"]:7.1f}  simulated {row["drop_simulated"]:7.1f}'
                      f'  residual {row["drop_residual"]:+6.1f}')
            print(f'  max |residual| {r["max_abs_drop_residual"]:.1f} s; max lateness '
                  f'{r["max_lateness_predicted"]:.1f} predicted, '
                  f'{r["max_lateness_simulated"]:.1f} simulated; makespan '
                  f'{r["makespan_predicted"]:.1f} predicted, {r["makespan_simulated"]:.1f} '
                  'simulated')
    return 0


if __name__ == '__main__':
    sys.exit(main())
