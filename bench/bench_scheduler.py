"""Time per selection of the scheduling service's waiting-package orders: HeapOrder (the SS's,
O(log n)) against NaiveScan (a linear scan per selection, O(n)), for FCFS and EDF keys, at
10 .. 10^5 pending packages, measured in the same run.

One *selection* is what SchedulerMachine.react does when the AGV is free, ``order.pop()``,
followed by ``order.push()`` of a new arrival so that the order keeps n packages (a steady
SS). Each figure is the per-operation time of a batch sized to take ~0.2 s, repeated; the
best (minimum) and the median of the repeats are reported. Packages are seeded random:
arrival times increasing, deadlines uniform over 10^5 s.

    python bench/bench_scheduler.py [--out out/bench] [--quick]      (or ./apds bench scheduler)
"""

from __future__ import annotations

import math
import random
import sys
import time

from apds_ros2.package import Package
from apds_ros2.scheduler.policies import HeapOrder, NaiveScan, edf_key, fcfs_key
from apds_ros2.tools.bench import (
    bench_args,
    figure,
    figures_table,
    fmt,
    markdown_table,
    spread,
    write_result,
)

SIZES = (10, 100, 1_000, 10_000, 100_000)
KEYS = {'FCFS': fcfs_key, 'EDF': edf_key}
IMPLS = {'HeapOrder': HeapOrder, 'NaiveScan': NaiveScan}
COMMAND = './apds bench scheduler'


class Feed:
    """Seeded packages: arrival increasing, deadline random."""

    def __init__(self, seed: int) -> None:
        self._rng = random.Random(seed)
        self._id = 0
        self._t = 0.0

    def next(self) -> Package:
        self._id += 1
        self._t += self._rng.random()
        return Package(id=self._id, house_number=self._rng.randint(1, 3), location_x=0.0,
                       location_y=0.0, delivery_time=float(self._rng.randint(1, 6)),
                       deadline=self._t + self._rng.uniform(0.0, 1e5), arrival_time=self._t)


def filled(impl: type, key, n: int, feed: Feed) -> HeapOrder:
    order = impl(key)
    for _ in range(n):
        order.push(feed.next())
    return order


def batch(order: HeapOrder, arrivals: list[Package]) -> float:
    """Seconds for len(arrivals) selections (pop the best, push one arrival)."""
    pop, push = order.pop, order.push
    started = time.perf_counter()
    for p in arrivals:
        pop()
        push(p)
    return time.perf_counter() - started


def measure(impl: type, key, n: int, repeats: int, budget: float) -> dict:
    feed = Feed(seed=n)
    order = filled(impl, key, n, feed)
    # Calibrate: how many selections fit in the budget (at least 5, at most 200k).
    probe = [feed.next() for _ in range(5)]
    per = max(batch(order, probe) / len(probe), 1e-8)
    m = int(min(200_000, max(5, budget / per)))
    times = []
    for _ in range(repeats):
        arrivals = [feed.next() for _ in range(m)]
        times.append(batch(order, arrivals) / m * 1e6)
    assert len(order) == n
    return {'n': n, 'ops_per_repeat': m, 'us_per_selection': spread(times)}


def main(argv: list[str] | None = None) -> int:
    p = bench_args('scheduler', __doc__.split('\n\n')[0], argv)
    p.add_argument('--repeats', type=int, default=5)
    args = p.parse_args(argv)
    repeats, budget = (3, 0.05) if args.quick else (args.repeats, 0.2)
    rows = {}
    for key_name, key in KEYS.items():
        for impl_name, impl in IMPLS.items():
            for n in SIZES:
                r = measure(impl, key, n, repeats, budget)
                rows[(key_name, impl_name, n)] = r
                s = r['us_per_selection']
                print(f'  {key_name:<4} {impl_name:<9} n={n:>7}: best {s["best"]:10.3f} us, '
                      f'median {s["median"]:10.3f} us ({r["ops_per_repeat"]} ops x {repeats})',
                      flush=True)

    def best(key_name: str, impl_name: str, n: int) -> float:
        return rows[(key_name, impl_name, n)]['us_per_selection']['best']

    lo, hi = SIZES[0], SIZES[-1]
    log_ratio = math.log2(hi) / math.log2(lo)
    figures, growth = [], {}
    for key_name in KEYS:
        for impl_name in IMPLS:
            ts = [best(key_name, impl_name, n) for n in SIZES]
            # Least-squares slope of log t against log n: ~0 for log n, ~1 for n.
            xs, ys = [math.log(n) for n in SIZES], [math.log(t) for t in ts]
            mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
            slope = (sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True))
                     / sum((x - mx) ** 2 for x in xs))
            ratio = ts[-1] / ts[0]
            growth[f'{key_name} {impl_name}'] = {'ratio_hi_lo': ratio, 'loglog_slope': slope}
            if impl_name == 'HeapOrder':
                figures.append(figure(
                    f'{key_name} HeapOrder: t(10^5) / t(10)', ratio, 'x', COMMAND,
                    target=f'<= log2(10^5)/log2(10) = {log_ratio:.1f} (O(log n))',
                    met=ratio <= log_ratio, note=f'log-log slope {slope:.3f}'))
            else:
                figures.append(figure(
                    f'{key_name} NaiveScan: t(10^5) / t(10)', ratio, 'x', COMMAND,
                    note=f'log-log slope {slope:.3f} (O(n): 1)'))
        figures.append(figure(f'{key_name} selection at 10^5 pending, HeapOrder',
                              best(key_name, 'HeapOrder', hi), 'us', COMMAND))
        figures.append(figure(f'{key_name} selection at 10^5 pending, NaiveScan',
                              best(key_name, 'NaiveScan', hi), 'us', COMMAND))

    table_rows = []
    for n in SIZES:
        row = [f'{n:,}']
        for key_name in KEYS:
            h, s = best(key_name, 'HeapOrder', n), best(key_name, 'NaiveScan', n)
            hm = rows[(key_name, 'HeapOrder', n)]['us_per_selection']['median']
            sm = rows[(key_name, 'NaiveScan', n)]['us_per_selection']['median']
            row += [f'{fmt(h, 2)} ({fmt(hm, 2)})', f'{fmt(s, 2)} ({fmt(sm, 2)})', f'{s / h:,.1f}x']
        table_rows.append(row)
    slope_row = ['log-log slope']
    for key_name in KEYS:
        slope_row += [f'{growth[f"{key_name} HeapOrder"]["loglog_slope"]:.3f}',
                      f'{growth[f"{key_name} NaiveScan"]["loglog_slope"]:.3f}', '']
    table_rows.append(slope_row)
    md = ('## Scheduler: time per selection (pop the best + push an arrival), us\n\n'
          f'Best of {repeats} batches (median in brackets), same run; `{COMMAND}`.\n\n'
          + markdown_table(('pending n', 'FCFS heap', 'FCFS naive', 'naive/heap',
                            'EDF heap', 'EDF naive', 'naive/heap'), table_rows)
          + '\n' + figures_table(figures, 2))
    write_result(args.out, 'scheduler', {
        'command': COMMAND, 'figures': figures, 'growth': growth, 'repeats': repeats,
        'measurements': [{'key': k, 'impl': i, **r} for (k, i, _), r in rows.items()]}, md)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
