"""The offline optimum for N identical vehicles: branch and bound over dispatch orders.

The fleet drives one way round, so a delivery's durations depend only on the package (its
house and delivery time), never on what the vehicle did before: job j is released (queued)
at r_j, its drop-off comes ``to_drop`` after its pickup, and its vehicle is available again
``busy`` after the pickup (busy >= to_drop). Vehicles are identical except for the time each
is first free (``free_at``). Objective, lexicographic as in optimal.py: first the maximum
lateness max_j (drop_j - d_j), then the makespan (latest drop-off - earliest arrival).

A schedule is a dispatch order, turned into times by the list rule (``list_schedule``): each
job in turn goes to the vehicle free earliest (ties: the lowest number), is picked up at
max(vehicle free, r_j) + lag and dropped at pickup + to_drop; the vehicle is free again at
pickup + busy.

Why searching dispatch orders loses no optimum (for any regular objective, i.e. one that no
earlier drop-off makes worse). Take an optimal schedule S* and order its jobs by pickup time
(ties: in each vehicle's sequence). List-schedule that order; let A_k and B_k be the sorted
vectors of the vehicles' free times after the first k jobs in the list schedule and in S*.
Claim: A_k <= B_k componentwise. True for k = 0 (both are sorted free_at). Job k+1 runs in
S* on a vehicle whose previous job is among the first k, so it is picked up at
p* >= max(b, r) + lag with b an entry of B_k; the list rule uses min A_k <= min B_k <= b, so
p = max(min A_k, r) + lag <= p*. Replacing the minimum of A_k by p + busy and b in B_k by
p* + busy >= p + busy keeps the order: for every t, #{A <= t} minus the removed minimum is
still >= #{B <= t} minus b. So by induction no job is picked up, hence dropped, later than
in S*: the list schedule is optimal too. The same lemma makes the dominance rule below sound.

``branch_and_bound``: depth first over dispatch prefixes, children in EDF order, the
incumbent the best of the FCFS and EDF dispatchers (``simulate_policy``) and any orders
given, so the result is never worse than they are. The state of a prefix is the sorted
vector of vehicle free times (which vehicle is which only names them). A prefix is pruned

* when its max lateness, or the earliest lateness an unscheduled job can still have (not
  picked up before max(r_j, earliest vehicle free) + lag), exceeds the incumbent's;
* on a tie there, when no completion can end before the incumbent's latest drop-off: every
  job's earliest drop, and a volume bound (u vehicles used take the remaining lag + busy,
  minus at most the u largest busy - to_drop for each one's last job, from at least the u
  earliest free times; the least over u of that sum / u);
* when dominated: the same jobs done, with sorted free times, max lateness and latest
  drop-off all no greater, seen before (any completion of it is then no better).

Comparisons are exact (no tolerance): every bound is a monotone float expression of what
the list rule computes, so the search is exact in floating point, not only in theory.
``brute_force`` tries every permutation; the tests hold the two equal.
"""

from __future__ import annotations

import bisect
import itertools
import math
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace

from apds_ros2 import constants as c

POLICIES = (c.FCFS, c.EDF)
NODE_LIMIT = 100_000     # prefixes bounded before branch_and_bound gives up proving
BRUTE_FORCE_MAX = 9      # n! orders: beyond this brute force is refused


@dataclass(frozen=True)
class FleetJob:
    id: int
    release: float      # s: when it is queued (arrival)
    to_drop: float      # s: from leaving the station (pickup time) to its drop-off
    busy: float         # s: from pickup until the vehicle is back, available again (>= to_drop)
    deadline: float     # s


@dataclass(frozen=True)
class FleetSchedule:
    order: tuple[int, ...]                 # job ids in dispatch order
    vehicle: dict[int, int]                # job id -> vehicle (1..m)
    pickup: dict[int, float]
    drop: dict[int, float]
    max_lateness: float
    makespan: float
    proven: bool = False    # branch_and_bound / brute_force: optimal (False: node limit hit)
    nodes: int = 0          # prefixes bounded (what node_limit counts)
    pruned: int = 0         # by the bounds
    dominated: int = 0      # by a prefix seen before

    @property
    def objective(self) -> tuple[float, float]:
        return (self.max_lateness, self.makespan)


def fcfs_key(j: FleetJob) -> tuple:
    return (j.release, j.id)


def edf_key(j: FleetJob) -> tuple:
    return (j.deadline, j.release, j.id)


KEYS = {c.FCFS: fcfs_key, c.EDF: edf_key}


def better(a: tuple[float, float], b: tuple[float, float] | None) -> bool:
    """Is (max lateness, makespan) ``a`` strictly better than ``b``? Exact."""
    return b is None or a[0] < b[0] or (a[0] == b[0] and a[1] < b[1])


def _time(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ValueError(f'{name} must be a finite time >= 0 s, got {value!r}')


def validate(jobs: Sequence[FleetJob], free_at: Sequence[float],
             lag: float) -> dict[int, FleetJob]:
    """The jobs by id, or ValueError saying what is wrong."""
    if len(free_at) == 0:
        raise ValueError('free_at is empty: need at least one vehicle (m >= 1)')
    for v, t in enumerate(free_at, 1):
        _time(f'free_at of vehicle {v}', t)
    _time('lag', lag)
    if len(jobs) == 0:
        raise ValueError('no jobs to schedule')
    by_id: dict[int, FleetJob] = {}
    for j in jobs:
        if j.id in by_id:
            raise ValueError(f'duplicate job id {j.id}')
        for name in ('release', 'to_drop', 'busy', 'deadline'):
            _time(f'job {j.id}: {name}', getattr(j, name))
        if j.busy < j.to_drop:
            raise ValueError(f'job {j.id}: busy {j.busy} s < to_drop {j.to_drop} s (the '
                             'vehicle cannot be back before it has dropped the package)')
        by_id[j.id] = j
    return by_id


def _run(by_id: dict[int, FleetJob], order: Sequence[int], free_at: Sequence[float],
         lag: float) -> FleetSchedule:
    """The list rule, unchecked. The search repeats these float operations exactly."""
    free = list(free_at)
    vehicle, pickup, drop = {}, {}, {}
    late = -math.inf
    for jid in order:
        j = by_id[jid]
        v = min(range(len(free)), key=lambda k: (free[k], k))
        p = max(free[v], j.release) + lag
        d = p + j.to_drop
        free[v] = p + j.busy
        vehicle[jid], pickup[jid], drop[jid] = v + 1, p, d
        late = max(late, d - j.deadline)
    first = min(j.release for j in by_id.values())
    return FleetSchedule(order=tuple(order), vehicle=vehicle, pickup=pickup, drop=drop,
                         max_lateness=late, makespan=max(drop.values()) - first)


def _check_order(by_id: dict[int, FleetJob], order: Sequence[int]) -> None:
    if len(order) != len(by_id) or set(order) != set(by_id):
        raise ValueError(f'order {tuple(order)} is not a permutation of the job ids '
                         f'{tuple(sorted(by_id))}')


def list_schedule(jobs: Sequence[FleetJob], order: Sequence[int], free_at: Sequence[float],
                  lag: float = 0.0) -> FleetSchedule:
    """The times of dispatch order ``order`` under the list rule (module docstring)."""
    by_id = validate(jobs, free_at, lag)
    _check_order(by_id, order)
    return _run(by_id, order, free_at, lag)


def _key(policy: str) -> Callable[[FleetJob], tuple]:
    if policy not in KEYS:
        raise ValueError(f'unknown policy {policy!r}: one of {", ".join(POLICIES)}')
    return KEYS[policy]


def policy_order(jobs: Sequence[FleetJob], policy: str) -> tuple[int, ...]:
    """The policy's priority order of all the jobs: FCFS by (release, id), EDF by (deadline,
    release, id). It is what the dispatcher does only if every job is already waiting when
    the first vehicle is free; otherwise see ``simulate_policy``."""
    return tuple(j.id for j in sorted(jobs, key=_key(policy)))


def _policy_dispatch(by_id: dict[int, FleetJob], policy: str, free_at: Sequence[float],
                     lag: float) -> tuple[int, ...]:
    key = _key(policy)
    waiting = sorted(by_id.values(), key=fcfs_key)
    free = sorted(free_at)
    order = []
    while waiting:
        t = free[0]
        ready = [j for j in waiting if j.release <= t]
        if not ready:       # the vehicle waits for the next release
            t = waiting[0].release
            ready = [j for j in waiting if j.release <= t]
        pick = min(ready, key=key)
        waiting.remove(pick)
        order.append(pick.id)
        p = max(free[0], pick.release) + lag
        free[0] = p + pick.busy
        free.sort()
    return tuple(order)


def simulate_policy(jobs: Sequence[FleetJob], policy: str, free_at: Sequence[float],
                    lag: float = 0.0) -> FleetSchedule:
    """The non-clairvoyant fleet dispatcher: whenever a vehicle is free (the earliest first;
    ties: the lowest number), it takes the policy's first of the jobs already released, or
    waits for the next release. Its schedule is the list schedule of the order it takes."""
    by_id = validate(jobs, free_at, lag)
    return _run(by_id, _policy_dispatch(by_id, policy, free_at, lag), free_at, lag)


def brute_force(jobs: Sequence[FleetJob], free_at: Sequence[float],
                lag: float = 0.0) -> FleetSchedule:
    """Every dispatch order (ids ascending first); the first best wins ties."""
    by_id = validate(jobs, free_at, lag)
    if len(by_id) > BRUTE_FORCE_MAX:
        raise ValueError(f'brute force over {len(by_id)}! orders: at most '
                         f'{BRUTE_FORCE_MAX} jobs')
    best: FleetSchedule | None = None
    for order in itertools.permutations(sorted(by_id)):
        s = _run(by_id, order, free_at, lag)
        if best is None or better(s.objective, best.objective):
            best = s
    assert best is not None
    return replace(best, proven=True)


def _volume_bound(free: Sequence[float], work: float, slacks: list[float]) -> float:
    """Least latest drop-off over the u vehicles a completion may use (module docstring),
    lowered by a relative 1e-9 since sums and divisions are not monotone in floats."""
    slacks = sorted(slacks, reverse=True)
    best = math.inf
    sum_free = sum_slack = 0.0
    for u in range(1, min(len(free), len(slacks)) + 1):
        sum_free += free[u - 1]
        sum_slack += slacks[u - 1]
        best = min(best, (sum_free + work - sum_slack) / u)
    return best - 1e-9 * (abs(best) + 1.0)


def branch_and_bound(jobs: Sequence[FleetJob], free_at: Sequence[float], lag: float = 0.0,
                     incumbents: Iterable[Sequence[int]] = (),
                     node_limit: int = NODE_LIMIT) -> FleetSchedule:
    """The optimal dispatch order (module docstring). ``incumbents``: orders to start from
    besides the FCFS and EDF dispatchers'. ``proven`` is False when ``node_limit`` prefixes
    were bounded before the search ended (each costs O(n + m), the cut children O(1)): the
    result is then the best found."""
    by_id = validate(jobs, free_at, lag)
    if node_limit < 1:
        raise ValueError(f'node_limit must be >= 1, got {node_limit}')
    js = sorted(by_id.values(), key=edf_key)
    rel = [j.release for j in js]
    to_drop = [j.to_drop for j in js]
    busy = [j.busy for j in js]
    dl = [j.deadline for j in js]
    first = min(rel)

    best: FleetSchedule | None = None
    starts = [_policy_dispatch(by_id, p, free_at, lag) for p in POLICIES]
    for order in incumbents:
        _check_order(by_id, order)
        starts.append(tuple(order))
    for order in starts:
        s = _run(by_id, order, free_at, lag)
        if best is None or better(s.objective, best.objective):
            best = s
    assert best is not None
    best_obj = best.objective
    best_last = max(best.drop.values())
    best_order: list[int] | None = None     # indices into js, when the search improves

    stats = {'nodes': 0, 'pruned': 0, 'dominated': 0}
    seen: dict[int, list[tuple[tuple[float, ...], float, float]]] = {}
    prefix: list[int] = []
    hit = False

    def dominated(done: int, free: tuple[float, ...], late: float, last: float) -> bool:
        points = seen.setdefault(done, [])
        for f, lt, ls in points:
            if lt <= late and ls <= last and all(a <= b for a, b in zip(f, free, strict=True)):
                return True
        points[:] = [p for p in points if not (late <= p[1] and last <= p[2] and all(
            a <= b for a, b in zip(free, p[0], strict=True)))]
        points.append((free, late, last))
        return False

    def go(free: tuple[float, ...], done: int, rest: list[int], late: float,
           last: float) -> None:
        nonlocal best_obj, best_last, best_order, hit
        if not rest:
            obj = (late, last - first)
            if better(obj, best_obj):
                best_obj, best_last, best_order = obj, last, list(prefix)
            return
        if stats['nodes'] >= node_limit:
            hit = True
            return
        stats['nodes'] += 1
        # Each remaining job's earliest drop, and the two largest of it and of its lateness:
        # a child's bound is at least the largest over the other jobs (its vehicles are free
        # no earlier), so most hopeless children are cut here in O(1).
        f0 = free[0]
        l1 = l2 = e1 = e2 = -math.inf
        la = ea = -1
        for i in rest:
            e = max(f0, rel[i]) + lag + to_drop[i]
            t = e - dl[i]
            if t > l1:
                l1, l2, la = t, l1, i
            elif t > l2:
                l2 = t
            if e > e1:
                e1, e2, ea = e, e1, i
            elif e > e2:
                e2 = e
        lb_late, lb_last = max(late, l1), max(last, e1)
        if lb_late > best_obj[0]:
            stats['pruned'] += 1
            return
        if lb_late >= best_obj[0]:
            if lb_last < best_last:
                lb_last = max(lb_last, _volume_bound(
                    free, sum(lag + busy[i] for i in rest), [busy[i] - to_drop[i] for i in rest]))
            if lb_last >= best_last:
                stats['pruned'] += 1
                return
        if dominated(done, free, late, last):
            stats['dominated'] += 1
            return
        tail = list(free[1:])
        for k, i in enumerate(rest):
            p = max(f0, rel[i]) + lag
            d = p + to_drop[i]
            c_late = max(late, d - dl[i], l2 if i == la else l1)
            c_last = max(last, d, e2 if i == ea else e1)
            if c_late > best_obj[0] or (c_late >= best_obj[0] and c_last >= best_last):
                stats['pruned'] += 1
                continue
            nxt = tail.copy()
            bisect.insort(nxt, p + busy[i])
            prefix.append(i)
            go(tuple(nxt), done | 1 << i, rest[:k] + rest[k + 1:], max(late, d - dl[i]),
               max(last, d))
            prefix.pop()
            if hit:
                return

    go(tuple(sorted(free_at)), 0, list(range(len(js))), -math.inf, -math.inf)
    if best_order is not None:
        best = _run(by_id, [js[i].id for i in best_order], free_at, lag)
        assert best.objective == best_obj
    return replace(best, proven=not hit, **stats)


# --- a small example --------------------------------------------------------------------------
def example() -> tuple[list[FleetJob], list[float]]:
    """Eight packages, two vehicles, the second back from a delivery at 20 s."""
    spec = [(0, 30, 60, 70), (0, 50, 100, 90), (5, 20, 40, 45), (10, 40, 80, 200),
            (15, 30, 60, 100), (30, 20, 40, 60), (40, 50, 100, 240), (45, 30, 60, 120)]
    jobs = [FleetJob(id=i + 1, release=float(r), to_drop=float(t), busy=float(b),
                     deadline=float(d)) for i, (r, t, b, d) in enumerate(spec)]
    return jobs, [0.0, 20.0]


def format_schedule(name: str, s: FleetSchedule) -> str:
    lines = [f'{name}: order {list(s.order)}  max lateness {s.max_lateness:+.1f} s  '
             f'makespan {s.makespan:.1f} s']
    for jid in sorted(s.order, key=lambda j: (s.vehicle[j], s.pickup[j])):
        lines.append(f'   vehicle {s.vehicle[jid]}  job {jid}  pickup {s.pickup[jid]:6.1f}'
                     f'  drop {s.drop[jid]:6.1f}')
    return '\n'.join(lines)


def main() -> int:
    jobs, free_at = example()
    lag = 2.0
    print(f'{len(jobs)} jobs, {len(free_at)} vehicles free at {free_at}, pickup lag {lag} s')
    print(' id release to_drop  busy deadline')
    for j in jobs:
        print(f'{j.id:>3} {j.release:>7.1f} {j.to_drop:>7.1f} {j.busy:>5.1f} {j.deadline:>8.1f}')
    for p in POLICIES:
        print(format_schedule(p, simulate_policy(jobs, p, free_at, lag)))
    best = branch_and_bound(jobs, free_at, lag)
    print(format_schedule('OPTIMAL', best))
    print(f'search: {best.nodes} nodes, {best.pruned} pruned, {best.dominated} dominated, '
          f'{"proven optimal" if best.proven else "node limit hit (best found)"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
