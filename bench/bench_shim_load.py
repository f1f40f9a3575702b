"""Load on the ros_shim endpoint: sustained requests/s and latency, on loopback only.

Course programs poll: 8 subscribers at the later ros_shim's 10 ms make ~800 requests/s, each
on a new connection (``requests.get`` without a session). This bench plays N such clients
(threads spread over worker processes), each looping GET over the course topics with a POST
of a velocity every ``--post-every`` requests, for a fixed ``--duration``; every loop is
bounded in time and count and the bench stops by itself.

Two phases (``--phase``): ``course`` paces every client at ``--period`` (default 10 ms, the
course's load), ``saturate`` lets them go as fast as they can (the endpoint's capacity on this
machine, shared with the load generator itself). Reported per phase: requests, errors,
sustained req/s, latency p50/p90/p99/max.

By default the endpoint under test is started here, as ``./apds sim`` in a subprocess of its
own (the course simulator is a separate program too), in a DDS domain of its own;
``--url`` targets one already running (loopback addresses only). --quick: 2 s per phase.

    ./apds bench shim                                      # both phases, 10 s each
    python bench/bench_shim_load.py --url http://127.0.0.1:3000 --phase course
"""

from __future__ import annotations

import ipaddress
import json
import multiprocessing as mp
import os
import socket
import statistics
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

from apds_ros2.tools.bench import (
    ROOT,
    bench_args,
    ensure_domain,
    figure,
    figures_table,
    load_now,
    loads,
    measured,
    require_samples,
    write_result,
)

COMMAND = './apds bench shim'
TOPICS = ('/time', '/AGVxPosition', '/AGVyPosition', '/AGVanglePosition', '/displacement',
          '/request', '/algorithm', '/AVGanglePosition')
MAX_REQUESTS_PER_CLIENT = 500_000
COURSE_TARGET = 800.0


def loopback_only(url: str) -> str:
    host = urllib.parse.urlsplit(url).hostname or ''
    for info in socket.getaddrinfo(host, None):
        if not ipaddress.ip_address(info[4][0]).is_loopback:
            raise SystemExit(f'{url}: {info[4][0]} is not a loopback address; this bench only '
                             f'loads endpoints on this machine')
    return url.rstrip('/')


def client(url: str, index: int, period: float, until: float, post_every: int,
           keep_alive: bool, raw: bool, out: list) -> None:
    """One course-like subscriber: GET its topics in turn (and POST now and then)."""
    import http.client
    lat: list[float] = []
    errors = 0
    u = urllib.parse.urlsplit(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=5) if keep_alive else None
    n = 0
    next_at = time.perf_counter()
    while n < MAX_REQUESTS_PER_CLIENT:
        now = time.perf_counter()
        if now >= until:
            break
        if period > 0:
            if now < next_at:
                time.sleep(min(next_at - now, until - now))
                continue
            next_at += period
            if next_at < now - period:       # fell behind: do not burst to catch up
                next_at = now + period
        n += 1
        if post_every and n % post_every == 0:
            method, path = 'POST', '/AGVxVelocity?Float64=0.0'
        else:
            method, path = 'GET', TOPICS[(index + n) % len(TOPICS)]
        t0 = time.perf_counter()
        try:
            if raw:
                with socket.create_connection((u.hostname, u.port), timeout=5) as s:
                    s.sendall(f'{method} {path} HTTP/1.1\r\nHost: {u.netloc}\r\n'
                              f'Connection: close\r\n\r\n'.encode())
                    chunks = []
                    while chunk := s.recv(65536):
                        chunks.append(chunk)
                reply = b''.join(chunks)
                head, _, body = reply.partition(b'\r\n\r\n')
                ok = head.startswith(b'HTTP/1.1 200')
            elif conn is not None:
                conn.request(method, path)
                resp = conn.getresponse()
                body = resp.read()
                ok = resp.status == 200
            else:
                req = urllib.request.Request(url + path, method=method)
                with urllib.request.urlopen(req, timeout=5) as resp:
                    body = resp.read()
                    ok = resp.status == 200
            json.loads(body)
        except (OSError, ValueError, urllib.error.URLError):
            ok = False
            if conn is not None:
                conn.close()
        lat.append(time.perf_counter() - t0)
        if not ok:
            errors += 1
    out.append((lat, errors))


def worker(url: str, indices: list[int], period: float, start: float, duration: float,
           post_every: int, keep_alive: bool, raw: bool, queue: mp.Queue) -> None:
    out: list = []
    time.sleep(max(0.0, start - time.time()))
    until = time.perf_counter() + duration
    threads = [threading.Thread(target=client, args=(url, i, period, until, post_every,
                                                     keep_alive, raw, out)) for i in indices]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=duration + 30)
    queue.put(out)


def run_phase(url: str, name: str, clients: int, processes: int, period: float,
              duration: float, post_every: int, keep_alive: bool, raw: bool,
              server_pid: int | None) -> dict:
    ctx = mp.get_context('fork')
    queue = ctx.Queue()
    start = time.time() + 0.5
    groups = [list(range(p, clients, processes)) for p in range(processes)]
    procs = [ctx.Process(target=worker, args=(url, g, period, start, duration, post_every,
                                              keep_alive, raw, queue), daemon=True)
             for g in groups if g]
    for p in procs:
        p.start()
    time.sleep(max(0.0, start - time.time()))
    cpu0 = cpu_seconds(server_pid)
    results = []
    for _ in procs:
        results.extend(queue.get(timeout=duration + 60))
    cpu = cpu_seconds(server_pid) - cpu0
    for p in procs:
        p.join(timeout=10)
    lat = sorted(x for r, _ in results for x in r)
    errors = sum(e for _, e in results)
    n = len(lat)

    def pct(q: float) -> float:
        return lat[min(n - 1, int(q * n))] * 1e3 if n else float('nan')
    return {'phase': name, 'clients': clients, 'period_s': period, 'duration_s': duration,
            'keep_alive': keep_alive, 'requests': n, 'errors': errors,
            'req_per_s': n / duration, 'p50_ms': pct(0.50), 'p90_ms': pct(0.90),
            'p99_ms': pct(0.99), 'max_ms': lat[-1] * 1e3 if n else float('nan'),
            'mean_ms': statistics.fmean(lat) * 1e3 if n else float('nan'),
            'server_cpu': cpu / duration if server_pid else None}


def cpu_seconds(pid: int | None) -> float:
    """User + system CPU seconds of a process (Linux /proc), 0 if unknown."""
    if not pid:
        return 0.0
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return 0.0


def start_endpoint(port: int, duration: float) -> subprocess.Popen:
    if 'ROS_DOMAIN_ID' not in os.environ:
        raise SystemExit('set ROS_DOMAIN_ID to a free DDS domain (or pass --url)')
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return subprocess.Popen(
        [sys.executable, '-m', 'apds_ros2.tools.cli', 'sim', '--port', str(port), '--rtf', '2',
         '--duration', str(duration)], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)


def wait_up(url: str, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            with urllib.request.urlopen(url + '/', timeout=1) as r:
                json.loads(r.read())
                return
        except (OSError, ValueError):
            time.sleep(0.2)
    raise SystemExit(f'no ros_shim endpoint answered at {url} within {timeout:.0f} s')


def main(argv: list[str] | None = None) -> int:
    p = bench_args('shim', __doc__.split('\n\n')[0], argv)
    p.add_argument('--url', default='', help='an endpoint already running (loopback only)')
    p.add_argument('--port', type=int, default=0, help='port for the endpoint started here')
    p.add_argument('--phase', choices=('course', 'saturate', 'both'), default='both')
    p.add_argument('--clients', type=int, default=8, help='subscribers (default 8)')
    p.add_argument('--processes', type=int, default=2, help='client processes (default 2)')
    p.add_argument('--period', type=float, default=0.01,
                   help='course phase: seconds between one client\'s requests (default 0.01)')
    p.add_argument('--duration', type=float, default=10.0, help='seconds per phase (10)')
    p.add_argument('--post-every', type=int, default=10,
                   help='every Nth request is a velocity POST (0: none; default 10)')
    p.add_argument('--keep-alive', action='store_true',
                   help='reuse one connection per client (course programs do not)')
    p.add_argument('--client', choices=('raw', 'urllib'), default='raw',
                   help="'raw' (default): a bare socket per request, so the load generator "
                        "takes little of the CPU it shares with the endpoint; 'urllib': as a "
                        'course program does')
    args = p.parse_args(argv)
    if not (0 < args.duration <= 300 and 1 <= args.clients <= 256 and args.processes >= 1):
        p.error('duration 0..300 s, clients 1..256, processes >= 1')
    duration = 2.0 if args.quick else args.duration
    phases = ['course', 'saturate'] if args.phase == 'both' else [args.phase]
    proc = None
    if args.url:
        url = loopback_only(args.url)
    else:
        ensure_domain()
        port = args.port
        if not port:
            with socket.socket() as s:
                s.bind(('127.0.0.1', 0))
                port = s.getsockname()[1]
        url = f'http://127.0.0.1:{port}'
        proc = start_endpoint(port, len(phases) * (duration + 5) + 40)
    rows = []
    try:
        wait_up(url)
        time.sleep(1.0)          # let the simulator publish everything once
        for ph in phases:
            started = load_now()
            rows.append(measured(run_phase(
                url, ph, args.clients, args.processes, args.period if ph == 'course' else 0.0,
                duration, args.post_every, args.keep_alive,
                args.client == 'raw' and not args.keep_alive,
                proc.pid if proc is not None else None), started))
    finally:
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
    for r in rows:
        require_samples(f'requests in the {r["phase"]} phase', r['requests'], 1)
    how = (f'{args.clients} clients in {args.processes} processes, '
           f'{"keep-alive" if args.keep_alive else "a new connection per request"} '
           f'({"http.client" if args.keep_alive else args.client}), POST every '
           f'{args.post_every or "-"}, {duration:g} s per phase; {os.cpu_count()} CPUs shared '
           'with the load')
    table = ['| phase | requests | errors | req/s | p50 ms | p90 ms | p99 ms | max ms | '
             'server CPU |', '|---|---|---|---|---|---|---|---|---|']
    figures = []
    for r in rows:
        cpu = '-' if r['server_cpu'] is None else f'{100 * r["server_cpu"]:.0f} % of a core'
        table.append(f'| {r["phase"]} | {r["requests"]} | {r["errors"]} | '
                     f'{r["req_per_s"]:.0f} | {r["p50_ms"]:.2f} | {r["p90_ms"]:.2f} | '
                     f'{r["p99_ms"]:.2f} | {r["max_ms"]:.1f} | {cpu} |')
        load = loads([r])
        label = ('at the course\'s polling load (8 clients, 10 ms)' if r['phase'] == 'course'
                 else 'flat out (capacity)')
        target = (f'>= {COURSE_TARGET:g} req/s, 0 errors' if r['phase'] == 'course' else '')
        figures += [
            figure(f'ros_shim endpoint {label}: requests/s', r['req_per_s'], 'req/s', COMMAND,
                   target=target, load=load, readme='performance',
                   met=(r['req_per_s'] >= 0.95 * COURSE_TARGET and r['errors'] == 0)
                   if r['phase'] == 'course' else None,
                   note=f'p99 {r["p99_ms"]:.2f} ms, {r["errors"]} errors of {r["requests"]}'),
            figure(f'ros_shim endpoint {label}: latency p99', r['p99_ms'], 'ms', COMMAND,
                   load=load, note=f'p50 {r["p50_ms"]:.2f} ms, max {r["max_ms"]:.1f} ms')]
    md = (f'## ros_shim endpoint under load (loopback)\n\n{how}.\n\n'
          + '\n'.join(table) + '\n\n' + figures_table(figures, 2))
    write_result(args.out, 'shim', {'figures': figures, 'runs': rows, 'url_given': bool(args.url)},
                 md)
    return 0 if all(r['errors'] == 0 for r in rows) else 1


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
