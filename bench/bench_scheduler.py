"""The scheduling service's whole reaction to one /request message: SchedulerMachine (the SS's,
which works from the change in ids) against NaiveMachine (the algorithm before it, O(n) per
message, kept here only, as the reference), FCFS and EDF, at 10, 10^3 and 10^4 waiting
packages (10^4: the simulator's queue limit), in the same run and on the same messages.

Each message is what the SS node hands its machine on a /request: the whole ECS queue (as
``queue`` and as ``seen``) and the DS's status. Three kinds, each timed on its own:

    arrival     one new package at the tail of the queue
    withdrawal  one waiting package gone from the queue
    selection   the carried package delivered (gone from the queue) and the DS available and
                idle at the station: the next package selected

A repetition is arrival, withdrawal, an untimed arrival, selection (so n stays steady). The
machines get each message in turn and must answer alike (checked); the collector is off
while timing, as in timeit. A second SS machine (``split``) has its reads of the message
timed inside each reaction (``read``: the ids into a set and diffed with the last ones, and
the previous message let go: O(n), at C speed), so ``bookkeeping`` = split - read is the
part that must be O(k log n) (for k = 1 here: at most log2(10^4)/log2(10) = 4x from 10 to
10^4). And what the node does before its machine, O(n) and not the machine's: rclpy
deserialising a PackageQueue of n and converting it to packages.

    python bench/bench_scheduler.py [--out out/bench] [--quick]      (or ./apds bench scheduler)
"""

from __future__ import annotations

import gc
import math
import random
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

from apds_ros2 import constants as c
from apds_ros2.delivery.machine import Phase
from apds_ros2.package import Package, package_problem
from apds_ros2.scheduler.machine import DsView, SchedulerMachine, SsInputs, SsOutputs
from apds_ros2.tools.bench import (
    bench_args,
    figure,
    fmt,
    load_now,
    markdown_table,
    measured,
    write_result,
)

SIZES = (10, 1_000, 10_000)
QUICK_SIZES = (10, 1_000)
KINDS = ('arrival', 'withdrawal', 'selection')
# machine: the SS's, timed whole; naive: the reference; split: the SS's again, its reads
# timed inside each reaction (read), so split - read is its bookkeeping.
PARTS = ('machine', 'naive', 'split', 'read')
COMMAND = './apds bench scheduler'


class NaiveMachine(SchedulerMachine):
    """The SS machine as it was: every /request scans the whole queue (arrivals, withdrawals)
    and every recovery check scans, or sorts, the latest queue seen. The reference."""

    def _see(self, seen: Sequence[Package]) -> None:
        self.seen = tuple(seen)

    def _dispatch(self, package_id: int) -> None:
        self.dispatched.add(package_id)

    def _take_queue(self, queue: Sequence[Package], t: float,
                    seen: object = None) -> tuple[list[Package], list[int]]:
        present: set[int] = set()
        arrived = []
        for p in queue:
            present.add(p.id)
            if p.id in self.dispatched or p.id in self.order:
                continue
            stamped = replace(p, arrival_time=t)
            self.order.push(stamped)
            arrived.append(stamped)
        withdrawn = sorted(pid for pid in self.order.ids() if pid not in present)
        for pid in withdrawn:
            self.order.remove(pid)
        return arrived, withdrawn

    def _lost_selection(self, t: float) -> Package | None:
        if self.ds is None or not self.ds.idle_at_station:
            return None
        for p in sorted(self.seen, key=lambda p: p.id):
            if (p.id in self.dispatched and package_problem(p) is None
                    and self._waited(self.sent_at.get(p.id, self.active_since), t)):
                return p
        return None

    def _availability_lost(self, t: float, available: bool | None) -> bool:
        ds = self.ds
        if (self.agv_available or available is not None or ds is None or not ds.announced
                or not ds.idle_at_station or not self._waited(self.active_since, t)):
            return False
        return not any(p.id in self.dispatched for p in self.seen)


MACHINES: dict[str, Callable[[str], SchedulerMachine]] = {
    'machine': SchedulerMachine, 'naive': NaiveMachine, 'split': SchedulerMachine}


class Feed:
    """Seeded packages as the ECS queues them: ids and arrivals increasing, deadlines random."""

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


class ReadClock:
    """Times the O(n) part of a reaction inside that very reaction: wraps one machine's reads
    of its message (``_read_seen``, which also lets the previous message go, and
    ``_read_queue``)."""

    def __init__(self, m: SchedulerMachine) -> None:
        self.spent = 0.0
        m._read_seen = self._timed(m._read_seen)
        m._read_queue = self._timed(m._read_queue)

    def _timed(self, read: Callable) -> Callable:
        def timed(arg):
            started = time.perf_counter()
            change = read(arg)
            self.spent += time.perf_counter() - started
            return change
        return timed


AT_STATION = DsView(phase=Phase.AT_STATION, announced=True)


def run_size(algorithm: str, n: int, repeats: int) -> dict[str, dict[str, list[float]]]:
    """Per-message microseconds, {part: {kind: [...]}} for PARTS, over ``repeats`` cycles
    with n packages waiting."""
    feed, rng = Feed(seed=n), random.Random(n + 1)
    machines = {name: make(algorithm) for name, make in MACHINES.items()}
    times: dict[str, dict[str, list[float]]] = {
        name: {k: [] for k in KINDS} for name in PARTS}
    queue = [feed.next() for _ in range(n + 1)]
    t = 0.0
    on_board: int | None = None

    def message(kind: str | None, **kw) -> None:
        nonlocal t, on_board
        t += 0.1
        msg = list(queue)        # the node hands each message over as a fresh list
        inp = SsInputs(t=t, queue=msg, seen=msg, **kw)
        outs: dict[str, SsOutputs] = {}
        for name, m in machines.items():
            clock.spent = 0.0
            started = time.perf_counter()
            outs[name] = m.react(inp)
            if kind is not None:
                times[name][kind].append((time.perf_counter() - started) * 1e6)
                if name == 'split':
                    times['read'][kind].append(clock.spent * 1e6)
        if not outs['machine'] == outs['naive'] == outs['split']:
            raise AssertionError(f'the machines differ at t={t:.1f}: {outs}')
        if outs['machine'].selected is not None:
            on_board = outs['machine'].selected.id

    clock = ReadClock(machines['split'])
    message(None, available=True, ds=AT_STATION)        # n waiting, one on board
    gc.collect()
    gc.disable()    # as timeit: the collector's full passes are the process's, not a message's
    try:
        cycles(repeats, queue, feed, rng, message, lambda: on_board)
    finally:
        gc.enable()
    assert all(m.pending == n for m in machines.values()), 'the bench lost its steady state'
    return times


def cycles(repeats: int, queue: list[Package], feed: Feed, rng: random.Random,
           message: Callable[..., None], on_board: Callable[[], int | None]) -> None:
    """Arrival, withdrawal, an untimed arrival, selection after delivery, ``repeats`` times."""
    for _ in range(repeats):
        carried = on_board()
        away = DsView(phase=Phase.TO_HOUSE, package_id=carried or 0)
        queue.append(feed.next())
        message('arrival', ds=away)
        waiting = [i for i, p in enumerate(queue) if p.id != carried]
        del queue[rng.choice(waiting)]
        message('withdrawal', ds=away)
        queue.append(feed.next())
        message(None, ds=away)
        queue[:] = [p for p in queue if p.id != carried]       # delivered
        message('selection', available=True, ds=AT_STATION)


def parse_times(n: int, repeats: int) -> list[float] | None:
    """Microseconds per /request of n packages in the node before its machine: rclpy's
    deserialisation and the conversion to packages. None without ROS."""
    try:
        from rclpy.serialization import deserialize_message, serialize_message

        from apds_interfaces.msg import PackageQueue
        from apds_ros2.messages import package_from_msg, package_to_msg
    except ImportError:
        return None
    feed = Feed(seed=n)
    raw = serialize_message(PackageQueue(packages=[package_to_msg(feed.next())
                                                   for _ in range(n)]))
    out = []
    for _ in range(repeats):
        started = time.perf_counter()
        msg = deserialize_message(raw, PackageQueue)
        packages = [package_from_msg(p) for p in msg.packages]
        out.append((time.perf_counter() - started) * 1e6)
        assert len(packages) == n
    return out


def median(values: list[float]) -> float:
    return statistics.median(values)


def main(argv: list[str] | None = None) -> int:
    p = bench_args('scheduler', __doc__.split('\n\n')[0], argv)
    p.add_argument('--repeats', type=int, default=None,
                   help='cycles (4 messages each) per size and algorithm (default 200; '
                        '--quick: 5)')
    args = p.parse_args(argv)
    started = load_now()
    sizes = QUICK_SIZES if args.quick else SIZES
    repeats = args.repeats if args.repeats is not None else (5 if args.quick else 200)
    runs: dict[str, dict] = {}
    for algorithm in c.ALGORITHMS:
        for n in sizes:
            runs[f'{algorithm} n={n}'] = {'algorithm': algorithm, 'n': n,
                                          'us': run_size(algorithm, n, repeats)}
    short = [key for key, r in runs.items() if any(
        len(r['us'][part][k]) != repeats for part in PARTS for k in KINDS)]
    if repeats < 1 or short:
        print(f'bench_scheduler: timed nothing or fewer than {repeats} messages of a kind '
              f'({", ".join(short) or "repeats < 1"})', file=sys.stderr)
        return 1
    for key, r in runs.items():
        us = r['us']
        print(f'  {key:<12}: ' + ', '.join(
            f'{k} {median(us["machine"][k]):.1f} / {median(us["naive"][k]):.1f} us'
            for k in KINDS) + ' (machine / naive, median)', flush=True)
    parse = {n: parse_times(n, min(repeats, 20)) for n in sizes}
    command = ' '.join([COMMAND] + ['--quick'] * args.quick
                       + ([f'--repeats {args.repeats}'] if args.repeats is not None else []))

    def med(algorithm: str, n: int, impl: str, kind: str) -> float:
        return median(runs[f'{algorithm} n={n}']['us'][impl][kind])

    def bookkeeping(algorithm: str, n: int, kind: str) -> tuple[float, float]:
        """Best and median of reaction - read, message by message."""
        us = runs[f'{algorithm} n={n}']['us']
        diffs = [w - r for w, r in zip(us['split'][kind], us['read'][kind], strict=True)]
        return min(diffs), median(diffs)

    lo, hi = sizes[0], sizes[-1]
    log_ratio = math.log2(hi) / math.log2(lo)
    figures = []
    for algorithm in c.ALGORITHMS:
        for kind in KINDS:
            m, nv = med(algorithm, hi, 'machine', kind), med(algorithm, hi, 'naive', kind)
            figures.append(figure(f'SS {algorithm}, {kind} at {hi:,} waiting: machine / naive',
                                  m, 'us', command, note=f'naive {nv:,.1f} us, {nv / m:,.1f}x',
                                  readme='performance'))
            (b_lo, m_lo), (b_hi, m_hi) = (bookkeeping(algorithm, lo, kind),
                                          bookkeeping(algorithm, hi, kind))
            ratio = b_hi / b_lo if b_lo > 0 else None
            figures.append(figure(
                f'{algorithm} {kind}: bookkeeping t({hi:,}) / t({lo})', ratio, 'x', command,
                target=f'<= log2({hi:,})/log2({lo}) = {log_ratio:.1f} (O(log n) for k = 1)',
                met=None if ratio is None else ratio <= log_ratio,
                note=f'reaction - read, best {b_lo:.2f} -> {b_hi:.2f} us, '
                     f'median {m_lo:.2f} -> {m_hi:.2f} us'))
    read_hi = median([med(a, hi, 'read', k) for a in c.ALGORITHMS for k in KINDS])
    figures.append(figure(f'read of a message at {hi:,} (ids diffed, the last one let go)',
                          read_hi, 'us', command, note='O(n), in C'))
    if parse[hi] is not None:
        figures.append(figure(f'node: deserialise + convert a /request of {hi:,}',
                              median(parse[hi]) / 1e3, 'ms', command,
                              note='O(n), before the machine; not the machine\'s'))

    rows = []
    for n in sizes:
        for kind in KINDS:
            row = [f'{n:,}', kind]
            for a in c.ALGORITHMS:
                m, nv = med(a, n, 'machine', kind), med(a, n, 'naive', kind)
                row += [fmt(m, 2), fmt(med(a, n, 'read', kind), 2),
                        fmt(bookkeeping(a, n, kind)[1], 2), fmt(nv, 2), f'{nv / m:,.1f}x']
            rows.append(row)
    parse_rows = [[f'{n:,}', '-' if v is None else fmt(median(v) / 1e3, 2)]
                  for n, v in parse.items()]
    md = ('## Scheduler: the SS machine\'s reaction to one /request message, us\n\n'
          f'Median of {repeats} messages of each kind, the SS machine and the naive one on '
          f'the same messages in the same run; read = the O(n) read of the message inside '
          f'the reaction, book = the rest (reaction - read, message by message); '
          f'`{command}`.\n\n'
          + markdown_table(('waiting n', 'message', 'FCFS machine', 'read', 'book',
                            'FCFS naive', 'naive/machine', 'EDF machine', 'read', 'book',
                            'EDF naive', 'naive/machine'), rows)
          + '\nBefore the machine, in the node (O(n), rclpy): deserialise a /request and '
            'convert it to packages, ms (median)\n\n'
          + markdown_table(('waiting n', 'parse ms'), parse_rows))
    raw = [{'algorithm': r['algorithm'], 'n': r['n'], 'part': part, 'message': kind,
            'us': values}
           for r in runs.values()
           for part, kinds in r['us'].items() for kind, values in kinds.items()]
    raw += [{'n': n, 'part': 'node parse', 'us': v} for n, v in parse.items() if v is not None]
    raw = [measured(r, started) for r in raw]
    write_result(args.out, 'scheduler', {
        'command': command, 'figures': figures,
        'repeats': repeats, 'sizes': list(sizes), 'runs': raw}, md)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
