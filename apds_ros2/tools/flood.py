"""Flood the ros_shim endpoint with malformed requests and check that nothing gave way.

Starts the ECS simulator (realtime, an empty queue and a clock that does not stop, like
``./apds sim``) and its ros_shim endpoint in this process, on real DDS, in a ROS domain of
their own; adds a few packages; sends ``--requests`` malformed requests of ~25 kinds from
``--threads`` client threads (a new connection each, as course programs do), with a few
connections left half-sent meanwhile; then checks that every request was answered 4xx with a
JSON reason, the simulator kept stepping, the queue is exactly as before, the stalled
connections were dropped, and a valid /addRequest still works. Prints the figures as JSON;
exit status 0 only if every check held.

    ./apds flood [--requests 10000] [--threads 4] [--json FILE]

``./apds flood`` claims a DDS domain of its own first (scripts/domain.sh), as ``./apds test``
does.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None, prog: str = 'python -m apds_ros2.tools.flood') -> int:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split('\n\n')[0])
    ap.add_argument('--requests', type=int, default=10000, help='malformed requests (10000)')
    ap.add_argument('--threads', type=int, default=4, help='client threads (4)')
    ap.add_argument('--stalled', type=int, default=8,
                    help='connections left half-sent during the flood (8)')
    ap.add_argument('--rtf', type=float, default=2.0, help='real-time factor (2, the course)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--json', default='', help='also write the figures here')
    args = ap.parse_args(argv)
    if not (1 <= args.requests <= 1_000_000 and 1 <= args.threads <= 64
            and 0 <= args.stalled <= 64 and 0 < args.rtf <= 100):
        ap.error('requests 1..1e6, threads 1..64, stalled 0..64, rtf in (0, 100]')
    from apds_ros2.shim.harness import flood_check, scenario_file, sim_endpoint
    with tempfile.TemporaryDirectory() as tmp:
        scenario = scenario_file(Path(tmp) / 'empty.yaml', [], max_time=1e6,
                                 all_delivered=False)
        t0 = time.monotonic()
        with sim_endpoint(scenario=scenario, rtf=args.rtf,
                          sim_params={'stop_at_end': False}) as ep:
            figures = flood_check(ep.shim.host, ep.shim.port, args.requests, args.threads,
                                  args.seed, args.stalled)
            figures['endpoint'] = ep.shim.stats()
            figures['sim_world_time_s'] = round(ep.sim.world.time, 3)
        figures['total_wall_s'] = round(time.monotonic() - t0, 3)
    text = json.dumps(figures, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text + '\n')
    return 0 if figures['ok'] else 1


if __name__ == '__main__':
    raise SystemExit(main())
