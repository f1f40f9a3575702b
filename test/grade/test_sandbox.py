"""The sandbox for untrusted course programs: small programs, written into scratch by each
test, try what a student's program might, and the host is checked from outside. The system
tests need root and `ip netns`; the unit tests (describe_exit, the jail's spec) need neither."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from apds_ros2.grade import jail
from apds_ros2.grade.jail import EXIT_EXEC, EXIT_SETUP, JailSpec, Limits, parse_spec
from apds_ros2.grade.netns import namespaces
from apds_ros2.grade.sandbox import (
    NetNamespace,
    Sandbox,
    default_readonly,
    describe_exit,
    sweep_stale,
)
from apds_ros2.grade.uids import lock_files, processes_of

ROOT = Path(__file__).resolve().parents[2]
OURS = f'apds-grade-{os.getpid()}-'


def _why_not() -> str | None:
    if os.geteuid() != 0:
        return 'the sandbox needs root (namespaces, mounts, uids)'
    try:
        subprocess.run(['ip', 'netns', 'list'], check=True, capture_output=True, timeout=10)
        subprocess.run(['unshare', '--version'], check=True, capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError) as exc:
        return f'`ip netns` or `unshare` is unavailable: {exc}'
    return None


@pytest.fixture
def _root_and_namespaces() -> None:
    """The sandbox's tests run where ./apds grade runs (as root, with ip netns): anywhere else
    they fail, saying why, rather than pass unrun."""
    why = _why_not()
    if why is not None:
        pytest.fail(f'{why}: run ./apds test as root')


needs_root = pytest.mark.usefixtures('_root_and_namespaces')
USED_UIDS: list[int] = []


def _mounts() -> set[str]:
    return set(Path('/proc/self/mounts').read_text().splitlines())


@pytest.fixture(scope='module')
def host() -> Iterator[None]:
    """After every system test here: no namespace, mount, uid lock or process of ours left."""
    before = _mounts()
    yield
    assert not [n for n in namespaces() if n.startswith(OURS)]
    new = _mounts() - before
    # Others' `ip netns add` (the lead's grader, say) may come and go meanwhile: only theirs.
    assert all(' /run/netns/' in m and OURS not in m for m in new), new
    assert not {f'uid-{u}.lock' for u in USED_UIDS} & set(lock_files())
    assert not [u for u in USED_UIDS if processes_of(u)]


@pytest.fixture
def netns(host: None) -> Iterator[NetNamespace]:
    with NetNamespace(uuid.uuid4().hex[:8]) as ns:
        yield ns


def _sandbox(ns: NetNamespace, scratch: Path, code: str, **kwargs: object) -> Sandbox:
    (scratch / 'prog.py').write_text(textwrap.dedent(code))
    box = Sandbox(ns, scratch, readonly=default_readonly(), **kwargs)
    USED_UIDS.append(box.uid)
    return box


def run(ns: NetNamespace, scratch: Path, code: str,
        **kwargs: object) -> tuple[int, str, str, Sandbox]:
    """Run ``code`` to its end in a sandbox (closed after); returncode, stdout, stderr."""
    out, err = scratch.parent / f'{scratch.name}.out', scratch.parent / f'{scratch.name}.err'
    with _sandbox(ns, scratch, code, **kwargs) as box, out.open('wb') as o, err.open('wb') as e:
        proc = box.start([sys.executable, 'prog.py'], o, e)
        returncode = proc.wait(30)
    assert not processes_of(box.uid)
    return returncode, out.read_text(), err.read_text(), box


def _wait_for_line(path: Path, timeout: float = 20.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        text = path.read_text() if path.exists() else ''
        if text.endswith('\n'):
            return text
        time.sleep(0.05)
    raise AssertionError(f'no line in {path} after {timeout} s')


@pytest.mark.system
@needs_root
def test_runs_as_its_own_uid_with_no_groups_and_the_venv(netns, tmp_path):
    rc, out, err, box = run(netns, tmp_path, '''
        import json, os, requests
        print(json.dumps({'ids': os.getresuid() + os.getresgid(), 'groups': os.getgroups(),
                          'requests': requests.__version__, 'cwd': os.getcwd()}))
    ''')
    assert rc == 0, err
    got = json.loads(out)
    assert got['ids'] == [box.uid] * 6 and box.uid != 0 and got['groups'] == []
    assert got['requests'] and got['cwd'] == str(tmp_path)
    assert box.describe_exit(rc) == 'exited with status 0'
    assert tmp_path.stat().st_uid == 0 and (tmp_path / 'prog.py').stat().st_uid == 0


@pytest.mark.system
@needs_root
def test_reaches_its_endpoint_only(netns, tmp_path):
    endpoint = netns.listen()
    host = socket.create_server(('127.0.0.1', 0))      # on the host: it never accepts
    host_port = host.getsockname()[1]

    def echo() -> None:
        conn, _ = endpoint.accept()
        with conn:
            conn.sendall(conn.recv(64).upper())

    server = threading.Thread(target=echo, daemon=True)
    server.start()
    try:
        rc, out, err, _ = run(netns, tmp_path, f'''
            import json, os, socket
            with socket.create_connection(('127.0.0.1', 3000), timeout=5) as s:
                s.sendall(b'ping')
                reply = s.recv(64).decode()
            try:
                socket.create_connection(('127.0.0.1', {host_port}), timeout=2).close()
                host = 'reached'
            except OSError as exc:
                host = type(exc).__name__
            print(json.dumps({{'reply': reply, 'host': host,
                              'ifaces': sorted(os.listdir('/sys/class/net')),
                              'names': sorted(n for _, n in socket.if_nameindex())}}))
        ''')
    finally:
        endpoint.close()
        host.close()
    assert rc == 0, err
    got = json.loads(out)
    assert got['reply'] == 'PING'
    assert got['host'] == 'ConnectionRefusedError'
    assert got['ifaces'] == got['names'] == ['lo']


@pytest.mark.system
@needs_root
def test_writes_its_scratch_only_and_reads_no_secrets(netns, tmp_path):
    scratch = tmp_path / 'scratch'
    scratch.mkdir()
    tag = uuid.uuid4().hex
    secret = Path('/root') / f'apds-grade-secret-{tag}'
    secret.write_text('secret')
    secret.chmod(0o644)     # readable by anyone on the host: hidden is what protects it
    targets = {'scratch': scratch / 'mine', 'repo': ROOT / f'apds-grade-{tag}',
               'tmp': Path('/tmp') / f'apds-grade-{tag}', 'shm': Path('/dev/shm') / tag,
               'parent': tmp_path / f'apds-grade-{tag}', 'root': Path('/root') / tag}
    try:
        rc, out, err, _ = run(netns, scratch, f'''
            import json
            wrote = {{}}
            for name, path in {json.dumps({k: str(v) for k, v in targets.items()})}.items():
                try:
                    with open(path, 'w') as f:
                        f.write('x')
                    wrote[name] = True
                except OSError as exc:
                    wrote[name] = exc.strerror
            try:
                read = open({str(secret)!r}).read()
            except OSError as exc:
                read = exc.strerror
            print(json.dumps({{'wrote': wrote, 'read': read}}))
        ''')
    finally:
        secret.unlink()
    assert rc == 0, err
    got = json.loads(out)
    assert got['wrote']['scratch'] is True and (scratch / 'mine').read_text() == 'x'
    assert got['wrote']['shm'] is True          # its own /dev/shm ...
    for name in ('repo', 'tmp', 'parent', 'root'):
        assert got['wrote'][name] == 'Read-only file system', name
    assert got['read'] == 'No such file or directory'
    for name in ('repo', 'tmp', 'shm', 'parent', 'root'):
        assert not targets[name].exists(), name   # ... and nothing of it on the host
    assert (scratch / 'mine').stat().st_uid == 0        # handed back to root


@pytest.mark.system
@needs_root
def test_sees_only_its_own_processes(netns, tmp_path):
    rc, out, err, _ = run(netns, tmp_path, '''
        import json, os
        print(json.dumps({'pids': sorted(int(p) for p in os.listdir('/proc') if p.isdigit()),
                          'me': os.getpid()}))
    ''')
    assert rc == 0, err
    got = json.loads(out)
    assert got['pids'] == [got['me']]


@pytest.mark.system
@needs_root
def test_cpu_time_limit_ends_it_with_sigxcpu(netns, tmp_path):
    rc, _, err, box = run(netns, tmp_path, 'while True:\n    pass\n', limits=Limits(cpu_s=1))
    assert rc == 128 + signal.SIGXCPU, err
    assert box.describe_exit(rc) == 'killed by SIGXCPU: its CPU time limit (1 s) ran out'


@pytest.mark.system
@needs_root
def test_memory_and_open_files_are_capped(netns, tmp_path):
    rc, out, err, _ = run(netns, tmp_path, '''
        import json
        try:
            hog = bytearray(300 * 1024 * 1024)
            memory = 'allocated'
        except MemoryError:
            memory = 'MemoryError'
        files = []
        try:
            while len(files) < 1000:
                files.append(open('prog.py'))
        except OSError as exc:
            error = exc.strerror
        print(json.dumps({'memory': memory, 'files': len(files), 'error': error}))
    ''', limits=Limits(memory_mb=200, open_files=32))
    assert rc == 0, err
    got = json.loads(out)
    assert got['memory'] == 'MemoryError'
    assert 20 < got['files'] < 32 and got['error'] == 'Too many open files'


@pytest.mark.system
@needs_root
def test_fork_bomb_is_capped_and_dies_at_stop(netns, tmp_path):
    out = tmp_path.parent / 'bomb.out'
    box = _sandbox(netns, tmp_path, '''
        import os, time
        born = 0
        try:
            while born < 1000:
                if os.fork() == 0:
                    time.sleep(3600)
                    os._exit(0)
                born += 1
        except OSError:
            pass
        print(born, flush=True)
        time.sleep(3600)
    ''', limits=Limits(processes=16))
    with box, out.open('wb') as o, open(os.devnull, 'wb') as e:
        proc = box.start([sys.executable, 'prog.py'], o, e)
        born = int(_wait_for_line(out))
        assert 0 < born < 16
        assert len(processes_of(box.uid)) == born + 1     # every child, and the bomb
        box.stop()
        assert not processes_of(box.uid)
        assert box.describe_exit(proc.returncode) == 'killed by SIGTERM (stopped by the grader)'
        box.stop()                                      # idempotent


@pytest.mark.system
@needs_root
def test_a_program_deaf_to_sigterm_is_killed(netns, tmp_path):
    out = tmp_path.parent / 'deaf.out'
    box = _sandbox(netns, tmp_path, '''
        import signal, time
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print('ready', flush=True)
        time.sleep(3600)
    ''')
    with box, out.open('wb') as o, open(os.devnull, 'wb') as e:
        proc = box.start([sys.executable, 'prog.py'], o, e)
        _wait_for_line(out)
        assert box.describe_exit(proc.poll()) == 'still running'
        started = time.monotonic()
        box.stop(grace=0.5)
        assert time.monotonic() - started < 5
        assert not processes_of(box.uid)
        assert box.describe_exit(proc.returncode) == 'killed by SIGKILL (stopped by the grader)'


@pytest.mark.system
@needs_root
def test_a_double_forked_daemon_dies_with_the_program(netns, tmp_path):
    rc, out, err, box = run(netns, tmp_path, '''
        import os, time
        if os.fork() == 0:
            os.setsid()
            if os.fork() == 0:
                time.sleep(3600)
            os._exit(0)
        time.sleep(0.3)
        print('daemonised', flush=True)
    ''')
    assert rc == 0 and out == 'daemonised\n', err
    assert not processes_of(box.uid)       # run() checked already before close's stop()


@pytest.mark.system
@needs_root
def test_a_missing_command_is_named(netns, tmp_path):
    with Sandbox(netns, tmp_path) as box, open(os.devnull, 'wb') as o, \
            (tmp_path.parent / 'missing.err').open('wb') as e:
        USED_UIDS.append(box.uid)
        rc = box.start(['/nonexistent/program'], o, e).wait(30)
    assert rc == EXIT_EXEC
    assert 'could not be executed' in box.describe_exit(rc)
    assert (tmp_path.parent / 'missing.err').read_text().count('\n') == 1


@pytest.mark.system
@needs_root
def test_a_failed_setup_never_runs_the_program(netns, tmp_path):
    scratch, gone = tmp_path / 'scratch', tmp_path / 'gone'
    scratch.mkdir()
    gone.mkdir()
    err = tmp_path / 'setup.err'
    with Sandbox(netns, scratch, readonly=[gone]) as box, open(os.devnull, 'wb') as o, \
            err.open('wb') as e:
        USED_UIDS.append(box.uid)
        gone.rmdir()                                    # vanishes before the jail binds it
        rc = box.start(['/bin/sh', '-c', f'touch {scratch}/ran'], o, e).wait(30)
    assert rc == EXIT_SETUP and 'never ran' in box.describe_exit(rc)
    assert err.read_text() == f'apds-grade jail: setup failed: read-only path {gone} ' \
        'does not exist\n'
    assert not (scratch / 'ran').exists()


@pytest.mark.system
@needs_root
def test_two_sandboxes_side_by_side(host, tmp_path):
    code = '''
        import socket
        with socket.create_connection(('127.0.0.1', 3000), timeout=5) as s:
            print(s.recv(64).decode())
    '''
    with NetNamespace('left') as left, NetNamespace('right') as right:
        servers = {'left': left.listen(), 'right': right.listen()}   # both on :3000
        for tag, sock in servers.items():
            def hello(sock: socket.socket = sock, tag: str = tag) -> None:
                conn, _ = sock.accept()
                with conn:
                    conn.sendall(tag.encode())
            threading.Thread(target=hello, daemon=True).start()
        boxes, procs, outs = {}, {}, {}
        try:
            for tag, ns in (('left', left), ('right', right)):
                (tmp_path / tag).mkdir()
                boxes[tag] = _sandbox(ns, tmp_path / tag, code)
                outs[tag] = tmp_path / f'{tag}.out'
                with outs[tag].open('wb') as o, open(os.devnull, 'wb') as e:
                    procs[tag] = boxes[tag].start([sys.executable, 'prog.py'], o, e)
            assert [p.wait(30) for p in procs.values()] == [0, 0]
        finally:
            for box in boxes.values():
                box.close()
            for sock in servers.values():
                sock.close()
        assert left.name != right.name and boxes['left'].uid != boxes['right'].uid
        assert {tag: outs[tag].read_text() for tag in outs} == {'left': 'left\n',
                                                                 'right': 'right\n'}


@pytest.mark.system
@needs_root
def test_sweep_stale_removes_a_dead_graders_namespace(host):
    dead = subprocess.Popen(['true'])
    dead.wait()
    name = f'apds-grade-{dead.pid}-stale'
    subprocess.run(['ip', 'netns', 'add', name], check=True)
    try:
        removed = sweep_stale()
        assert name in removed and name not in namespaces()
        assert not [n for n in removed if n.startswith(OURS)]
    finally:
        if name in namespaces():
            subprocess.run(['ip', 'netns', 'del', name], check=False)


# ---- no root needed ---------------------------------------------------------------------

@pytest.mark.unit
@pytest.mark.parametrize('returncode, limits, stopped, line', [
    (None, Limits(), False, 'still running'),
    (0, Limits(), False, 'exited with status 0'),
    (1, Limits(), False, 'exited with status 1'),
    (128 + signal.SIGXCPU, Limits(cpu_s=1), False,
     'killed by SIGXCPU: its CPU time limit (1 s) ran out'),
    (-signal.SIGXCPU, Limits(cpu_s=2.5), False,
     'killed by SIGXCPU: its CPU time limit (2.5 s) ran out'),
    (128 + signal.SIGXFSZ, Limits(file_size_mb=8), False,
     'killed by SIGXFSZ: it wrote past its file size limit (8 MB)'),
    (-signal.SIGKILL, Limits(), False, 'killed by SIGKILL'),
    (128 + signal.SIGKILL, Limits(), True, 'killed by SIGKILL (stopped by the grader)'),
    (128 + signal.SIGTERM, Limits(), True, 'killed by SIGTERM (stopped by the grader)'),
    (128 + signal.SIGSEGV, Limits(), False, 'killed by SIGSEGV'),
    (EXIT_SETUP, Limits(), False,
     'the sandbox could not be set up, so the program never ran (why: its stderr)'),
    (EXIT_EXEC, Limits(), False,
     'could not be executed: the command was not found or is not executable'),
])
def test_describe_exit(returncode, limits, stopped, line):
    assert describe_exit(returncode, limits, stopped) == line


SPEC = JailSpec(argv=('python3', 'prog.py'), env={'PATH': '/usr/bin'}, uid=61234,
                scratch='/tmp/scratch', readonly=('/opt/venv',), limits=Limits(cpu_s=2))


@pytest.mark.unit
def test_the_spec_survives_json():
    assert parse_spec(SPEC.to_json()) == SPEC


def _bad(**change: object) -> str:
    raw = json.loads(SPEC.to_json())
    raw.update(change)
    return json.dumps(raw)


@pytest.mark.unit
@pytest.mark.parametrize('text, why', [
    ('{', 'not JSON'),
    ('[]', 'not a JSON object'),
    (json.dumps({'argv': ['x']}), 'keys: missing'),
    (_bad(extra=1), "unknown ['extra']"),
    (_bad(argv=[]), 'argv'),
    (_bad(env={'A=B': 'c'}), 'env'),
    (_bad(uid=0), 'uid'),
    (_bad(uid=True), 'uid'),
    (_bad(scratch='relative'), 'scratch'),
    (_bad(scratch='/'), 'scratch'),
    (_bad(readonly='/opt'), 'readonly'),
    (_bad(limits={'cpu_s': 1}), 'limits'),
    (_bad(limits={**json.loads(SPEC.to_json())['limits'], 'processes': -1}), 'processes'),
])
def test_a_bad_spec_is_one_line_and_exit_setup(text, why, capfd):
    assert jail.main([text]) == EXIT_SETUP
    err = capfd.readouterr().err
    assert err.startswith('apds-grade jail: bad spec: ') and err.count('\n') == 1
    assert why in err


@pytest.mark.unit
def test_the_jail_refuses_to_confine_outside_its_namespace():
    with pytest.raises(OSError, match='PID 1'):
        jail.confine(SPEC)


@pytest.mark.unit
def test_limits_refuse_nonsense():
    with pytest.raises(ValueError, match='processes'):
        Limits(processes=0)
    with pytest.raises(ValueError, match='memory_mb'):
        Limits(memory_mb=1.5)


@pytest.mark.system
@needs_root
def test_hidden_folders_are_empty_but_its_scratch_inside_one_stays(netns):
    """The grader hides the submissions and its own output folder (other students' programs
    and results), though the case's scratch lies inside the latter; here inside the
    repository, which is bound back read-only after the hiding."""
    base = ROOT / 'out' / f'apds-grade-hidden-{uuid.uuid4().hex}'
    subs, out = base / 'submissions', base / 'out'
    (subs / 'bob').mkdir(parents=True)
    (subs / 'bob' / 'apds.py').write_text('# bob\n')
    (out / 'bob').mkdir(parents=True)
    (out / 'bob' / 'grade.json').write_text('{}')
    scratch = out / 'alice' / 'case1' / 'work'
    scratch.mkdir(parents=True)
    try:
        rc, out_text, err, _ = run(netns, scratch, f'''
            import json, os
            seen = {{}}
            for name in ({str(subs / 'bob' / 'apds.py')!r}, {str(out / 'bob' / 'grade.json')!r}):
                try:
                    seen[name] = open(name).read()
                except OSError as exc:
                    seen[name] = exc.strerror
            open('mine', 'w').write('x')
            print(json.dumps({{'seen': seen, 'subs': os.listdir({str(subs)!r}),
                              'readme': os.path.exists({str(ROOT / 'README.md')!r})}}))
            ''', hidden=(subs, out))
        assert rc == 0, err
        got = json.loads(out_text)
        assert set(got['seen'].values()) == {'No such file or directory'}, got
        assert got['subs'] == [] and got['readme'] is True
        assert (scratch / 'mine').read_text() == 'x'
    finally:
        shutil.rmtree(base)
