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

import contextlib
import json
import random
import socket
import threading
import time
import urllib.parse
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from apds_ros2.tools.options import at_least, command_parser, exit_guarded, output_file, positive


# --- a flood of malformed requests (also test/shim/test_fuzz_http.py) -----------------------
def _exchange(host: str, port: int, data: bytes, timeout: float = 15.0) -> bytes:
    """Send ``data`` on a new connection, half-close, and read the reply to its end."""
    with socket.create_connection((host, port), timeout=timeout) as s:
        with contextlib.suppress(OSError):        # the server may answer before it all went
            s.sendall(data)
            s.shutdown(socket.SHUT_WR)
        chunks = []
        while chunk := s.recv(65536):
            chunks.append(chunk)
    return b''.join(chunks)


def parse_reply(reply: bytes, to_head: bool = False) -> tuple[int, dict[str, str], bytes]:
    """(status, headers with lower-case names, body) of one HTTP/1.x reply; ValueError if it
    is not one (after any interim 100 Continue). ``to_head``: the reply to a HEAD, no body
    whatever its Content-Length says."""
    while reply.startswith(b'HTTP/1.1 100'):
        reply = reply.partition(b'\r\n\r\n')[2]
    head, sep, body = reply.partition(b'\r\n\r\n')
    if not sep:
        raise ValueError(f'no complete reply head: {reply[:80]!r}')
    lines = head.decode('iso-8859-1').split('\r\n')
    version, _, rest = lines[0].partition(' ')
    if version not in ('HTTP/1.0', 'HTTP/1.1'):
        raise ValueError(f'not an HTTP status line: {lines[0][:80]!r}')
    status = int(rest.split(' ', 1)[0])
    headers = {}
    for line in lines[1:]:
        name, _, value = line.partition(':')
        headers[name.strip().lower()] = value.strip()
    if to_head:
        return status, headers, b''
    length = int(headers.get('content-length', len(body)))
    if len(body) < length:
        raise ValueError(f'body of {len(body)} bytes, Content-Length {length}')
    return status, headers, body[:length]


def _request(method: str, target: str, headers: Iterable[str] = (), body: bytes = b'',
             version: str = 'HTTP/1.1') -> bytes:
    head = [f'{method} {target} {version}', 'Host: 127.0.0.1', 'Connection: close', *headers]
    if body:
        head.append(f'Content-Length: {len(body)}')
    return ('\r\n'.join(head) + '\r\n\r\n').encode('utf-8', 'surrogateescape') + body


def _q(value: str) -> str:
    return urllib.parse.quote(value, safe='', errors='surrogatepass')


def _malformed(rng: random.Random) -> tuple[str, bytes]:
    """One malformed request of a random kind: (kind, bytes). Each one has to be refused 4xx."""
    junk = ''.join(rng.choice('abcXYZ09!$&()*+,;=:@~-_.') for _ in range(rng.randint(1, 12)))
    bad_numbers = ['NaN', 'Infinity', '-Infinity', '1e999', '9' * 400, 'abc', '', 'true',
                   '[1,2]', '{"a":1}', '0x10', '1_000', '\u0663', '\u00b2']
    bad_adds = [
        'houseNumber', '{"houseNumber": 1}', '{bad json',
        json.dumps({'houseNumber': 9, 'delivery_time': 1, 'deadline': 500}),
        json.dumps({'houseNumber': 1, 'delivery_time': 1, 'deadline': -5}),
        json.dumps({'houseNumber': 1, 'delivery_time': -1, 'deadline': 500}),
        json.dumps({'houseNumber': 1, 'delivery_time': 1, 'deadline': 500,
                    'locationX': 5000, 'locationY': -5000}),
        '{"houseNumber": 1, "delivery_time": NaN, "deadline": 500}',
        '{"houseNumber": 1, "delivery_time": 1, "deadline": Infinity}',
        '{"houseNumber": 1, "houseNumber": 2, "delivery_time": 1, "deadline": 500}',
        json.dumps({'houseNumber': 2 ** 40, 'delivery_time': 1, 'deadline': 500}),
        json.dumps({'houseNumber': '\u202e1', 'delivery_time': 1, 'deadline': 500}),
        json.dumps({'houseNumber': 1, 'delivery_time': [0] * 50, 'deadline': 500}),
        '[' * 5000 + ']' * 5000]
    bad_ids = ['-1', str(2 ** 32), str(10 ** 30), '1.5', 'NaN', '"\u0663"', '{"id": -3}',
               '{"id": 1, "id": 2}', '{"time": 5}', '{"id": 7, "time": -1}',
               '{"id": 7, "time": NaN}', '{"id": 7, "time": 1e300}']
    kinds: list[tuple[str, Callable[[], bytes]]] = [
        ('garbage_line', lambda: bytes(rng.randrange(256) for _ in range(rng.randint(1, 40)))
         .replace(b'\r', b'').replace(b'\n', b'') + b'\r\n\r\n'),
        ('bad_method', lambda: _request(rng.choice(['BREW', 'PUT', 'DELETE', 'get', 'X' * 20]),
                                        '/time')),
        ('bad_version', lambda: _request('GET', '/time', version=rng.choice(
            ['HTTP/9.9', 'HTTP/2', 'http/1.1', 'HTTP/1.1x', 'FTP/1.0']))),
        ('unknown_topic', lambda: _request('GET', f'/{junk}nope')),
        ('bad_float', lambda: _request('POST', f'/AGVxVelocity?Float64='
                                               f'{_q(rng.choice(bad_numbers))}')),
        ('bad_velocity', lambda: _request('POST', '/AGVangularVelocity?Float64=1e9')),
        ('bad_type', lambda: _request('POST', f'/AGVyVelocity?{_q(junk)}=1')),
        ('bad_add', lambda: _request('POST', f'/addRequest?Dictionary='
                                             f'{_q(rng.choice(bad_adds))}')),
        ('bad_add_body', lambda: _request('POST', '/addRequest', body=(
            'Dictionary=' + _q(rng.choice(bad_adds))).encode())),
        ('bad_id', lambda: _request('POST', rng.choice(['/pickup', '/delivered']) +
                                    f'?Dictionary={_q(rng.choice(bad_ids))}')),
        ('bad_algorithm', lambda: _request('POST', f'/algorithm?String={_q(junk)}')),
        ('long_target', lambda: _request('GET', '/time?' + 'a' * rng.randint(8200, 9000))),
        ('long_line', lambda: b'GET /' + b'a' * 70000 + b' HTTP/1.1\r\n\r\n'),
        ('many_headers', lambda: _request('GET', '/time', [f'X-{i}: y' for i in range(120)])),
        ('long_header', lambda: _request('GET', '/time', ['X-Long: ' + 'y' * 9000])),
        ('big_body', lambda: _request('POST', '/AGVxVelocity',
                                      [f'Content-Length: {rng.randint(70000, 10 ** 9)}'])),
        ('bad_length', lambda: _request('POST', '/AGVxVelocity', [
            f'Content-Length: {rng.choice(["abc", "-1", "+5", "1_0", "1e3", " "])}'])),
        ('chunked', lambda: _request('POST', '/AGVxVelocity', ['Transfer-Encoding: chunked'])
         + b'5\r\nFloat\r\n0\r\n\r\n'),
        ('bad_utf8', lambda: _request('POST', '/AGVxVelocity?Float64=%ff%fe%ed%a0%80')),
        ('bad_utf8_body', lambda: _request('POST', '/AGVxVelocity', body=b'Float64=\xff\xfe')),
        ('odd_unicode_path', lambda: _request('GET', '/' + _q(rng.choice(
            ['\u202etime', 'ti\x00me', '\ud800', 'tim\u0435', '\ufeff/time'])))),
        ('many_fields', lambda: _request('POST', '/AGVxVelocity?' + '&'.join(
            f'a{i}=1' for i in range(70)))),
        ('ui_nothing', lambda: _request(rng.choice(['GET', 'POST']), f'/ui/{junk}')),
        ('ignored_bad', lambda: _request('POST', f'/time?Float64={_q(rng.choice(bad_numbers))}')),
    ]
    kind, build = kinds[rng.randrange(len(kinds))]
    return kind, build()


def flood_requests(host: str, port: int, requests: int, threads: int = 4,
                   seed: int = 0) -> dict[str, Any]:
    """Send ``requests`` malformed requests from ``threads`` client threads, each on a new
    connection. A request counts as an error unless it is answered 4xx with a JSON
    ``{"error": reason, "status": code}`` (no reply, a reset, non-JSON, a 2xx, a 5xx)."""
    lock = threading.Lock()
    statuses: dict[str, int] = {}
    kinds: dict[str, int] = {}
    problems: list[str] = []
    counts = {'sent': 0, 'errors': 0}

    def one(rng: random.Random) -> None:
        kind, data = _malformed(rng)
        problem = None
        status = 'none'
        try:
            status_code, _, body = parse_reply(_exchange(host, port, data))
            status = str(status_code)
            reply = json.loads(body)
            if not 400 <= status_code < 500:
                problem = f'{kind}: answered {status_code}: {body[:120]!r}'
            elif not (isinstance(reply, dict) and isinstance(reply.get('error'), str)
                      and reply['error'] and reply.get('status') == status_code):
                problem = f'{kind}: {status_code} without a reason: {body[:120]!r}'
        except (OSError, ValueError) as exc:
            problem = f'{kind}: {type(exc).__name__}: {exc}'
        with lock:
            counts['sent'] += 1
            statuses[status] = statuses.get(status, 0) + 1
            kinds[kind] = kinds.get(kind, 0) + 1
            if problem is not None:
                counts['errors'] += 1
                if len(problems) < 10:
                    problems.append(problem)

    def client(index: int, n: int) -> None:
        rng = random.Random(seed * 1000 + index)
        for _ in range(n):
            one(rng)

    shares = [requests // threads + (1 if i < requests % threads else 0) for i in range(threads)]
    workers = [threading.Thread(target=client, args=(i, n), name=f'flood_{i}', daemon=True)
               for i, n in enumerate(shares)]
    t0 = time.monotonic()
    for t in workers:
        t.start()
    for t in workers:
        t.join(timeout=600)
    wall = time.monotonic() - t0
    refused = sum(n for s, n in statuses.items() if s.isdigit() and 400 <= int(s) < 500)
    return {'requests': counts['sent'], 'threads': threads, 'answered': dict(sorted(
        statuses.items())), 'refused_4xx': refused, 'errors': counts['errors'],
        'error_samples': problems, 'kinds': dict(sorted(kinds.items())),
        'wall_s': round(wall, 3), 'req_per_s': round(counts['sent'] / wall, 1) if wall else None}


def _get_json(host: str, port: int, path: str) -> tuple[int, Any]:
    status, _, body = parse_reply(_exchange(host, port, _request('GET', path)))
    return status, json.loads(body)


def _post_json(host: str, port: int, path: str, name: str, value: str) -> tuple[int, Any]:
    data = _request('POST', f'{path}?{urllib.parse.urlencode({name: value})}')
    status, _, body = parse_reply(_exchange(host, port, data))
    return status, json.loads(body)


def _until(predicate: Callable[[], Any], timeout: float) -> Any:
    end = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() > end:
            return value
        time.sleep(0.02)


FLOOD_PACKAGES = ({'houseNumber': 1, 'delivery_time': 3, 'deadline': 700},
                  {'houseNumber': 2, 'delivery_time': 1.5, 'deadline': 1200.25},
                  {'houseNumber': 3, 'delivery_time': 6, 'deadline': 90000})
FLOOD_AFTER = {'houseNumber': 2, 'delivery_time': 2, 'deadline': 4321}


def flood_check(host: str, port: int, requests: int = 10000, threads: int = 4,
                seed: int = 0, stalled: int = 8,
                stall_limit_s: float = 12.0) -> dict[str, Any]:
    """The flood and its checks on a running endpoint + simulator (realtime, nothing else
    driving it): packages added before are all in the queue after, unaltered; the simulator
    stepped during the flood and still does; a valid /addRequest after it works; ``stalled``
    connections left half-sent during it were dropped (408) within ``stall_limit_s``. The
    figures and ``ok`` (every check held)."""
    def now() -> float:
        return float(_get_json(host, port, '/time')[1]['Float64'])

    def queue() -> list[dict[str, Any]]:
        return _get_json(host, port, '/request')[1]['List']

    checks: dict[str, bool] = {}
    before = queue()
    for package in FLOOD_PACKAGES:
        status, _ = _post_json(host, port, '/addRequest', 'Dictionary', json.dumps(package))
        checks.setdefault('adds_before_accepted', True)
        checks['adds_before_accepted'] &= status == 200
    _until(lambda: len(queue()) >= len(before) + len(FLOOD_PACKAGES), 5.0)
    queue_before = queue()
    added = queue_before[len(before):]
    checks['adds_before_queued'] = [{k: e[k] for k in FLOOD_PACKAGES[0]} for e in added] == \
        list(FLOOD_PACKAGES)

    holders = []
    for _ in range(stalled):           # half-sent requests, then silence (slow clients)
        s = socket.create_connection((host, port), timeout=stall_limit_s + 5)
        s.sendall(b'POST /AGVxVelocity?Float64=5 HTTP/1.1\r\nContent-Length: 10\r\n\r\nFlo')
        holders.append((s, time.monotonic()))
    sim0, t0 = now(), time.monotonic()
    figures = flood_requests(host, port, requests, threads, seed)
    sim1, t1 = now(), time.monotonic()
    checks['answered_all_4xx'] = figures['errors'] == 0
    checks['sim_stepped_during_flood'] = sim1 > sim0
    checks['sim_still_steps'] = bool(_until(lambda: now() > sim1, 5.0))
    checks['queue_intact'] = queue() == queue_before

    dropped = 0
    waits = []
    for s, opened in holders:
        with s:
            try:
                reply = b''
                while chunk := s.recv(65536):
                    reply += chunk
                dropped += parse_reply(reply)[0] == 408
            except (OSError, ValueError):
                pass
            waits.append(time.monotonic() - opened)
    checks['stalled_dropped'] = dropped == stalled and max(waits, default=0.0) < stall_limit_s

    package = FLOOD_AFTER
    status, reply = _post_json(host, port, '/addRequest', 'Dictionary', json.dumps(package))
    after = _until(lambda: len(q := queue()) > len(queue_before) and q, 5.0) or queue()
    new = after[len(queue_before):]
    checks['add_after_flood'] = status == 200 and after[:len(queue_before)] == queue_before \
        and len(new) == 1 and {k: new[0][k] for k in package} == package
    checks['velocity_untouched_by_stalled'] = \
        float(_get_json(host, port, '/AGVxVelocity')[1]['Float64']) != 5.0
    figures.update({
        'sim_time_advanced_s': round(sim1 - sim0, 3),
        'sim_s_per_wall_s': round((sim1 - sim0) / (t1 - t0), 3) if t1 > t0 else None,
        'queue_before_flood': len(queue_before), 'queue_after_flood': len(after),
        'added_after_flood': new[0] if new else None,
        'stalled': {'opened': stalled, 'dropped_408': dropped,
                    'max_open_s': round(max(waits, default=0.0), 3)},
        'checks': checks, 'ok': all(checks.values())})
    return figures


# --- the command ----------------------------------------------------------------------------
def main(argv: list[str] | None = None, prog: str = 'python -m apds_ros2.tools.flood') -> int:
    ap = command_parser(prog, __doc__.split('\n\n')[0])
    ap.add_argument('--requests', type=at_least(1, 1_000_000), default=10000,
                    help='malformed requests, 1..1e6 (10000)')
    ap.add_argument('--threads', type=at_least(1, 64), default=4, help='client threads, 1..64 (4)')
    ap.add_argument('--stalled', type=at_least(0, 64), default=8,
                    help='connections left half-sent during the flood, 0..64 (8)')
    ap.add_argument('--rtf', type=positive, default=2.0,
                    help='real-time factor, at most 100 (2, the course)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--json', type=output_file, default='', help='also write the figures here')
    args = ap.parse_args(argv)
    if args.rtf > 100:
        ap.error(f'argument --rtf: must be at most 100, got {args.rtf:g}')
    from apds_ros2.tools.sim_endpoint import sim_endpoint
    t0 = time.monotonic()
    with sim_endpoint(scenario='interactive', rtf=args.rtf,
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
    exit_guarded(main, 'python -m apds_ros2.tools.flood')
