"""The sandbox one untrusted course program runs in, per case: a uid of its own with no groups,
the case's network namespace (loopback only), a pid, ipc and mount namespace of its own where
everything is read-only but its scratch folder, and rlimits. The grader calls this library;
the confinement itself is done by jail.py, run as root and PID 1 of the new namespaces."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO

from apds_ros2.grade import jail
from apds_ros2.grade.jail import DEFAULT_LIMITS, EXIT_EXEC, EXIT_SETUP, HIDDEN, JailSpec, Limits
from apds_ros2.grade.netns import NetNamespace, sweep_namespaces
from apds_ros2.grade.uids import UidLease, kill_all_of, sweep_locks

__all__ = ['Limits', 'NetNamespace', 'Sandbox', 'default_readonly', 'describe_exit',
           'sweep_stale']

ROOT = Path(__file__).resolve().parents[2]
JAIL = Path(jail.__file__).resolve()


def default_readonly() -> list[Path]:
    """What a Python course program needs: the venv, the interpreter it was made from (here
    under a 0700 /root) and the repository (the project's own shim lives there)."""
    out: list[Path] = []
    # The workspace folders may be links elsewhere (a git worktree sharing one build).
    linked = [p.resolve() for p in (ROOT / '.venv', ROOT / 'build', ROOT / 'install')
              if p.is_symlink()]
    for path in (Path(sys.prefix), Path(sys.base_prefix), ROOT, *linked):
        if path.resolve() not in {p.resolve() for p in out}:
            out.append(path)
    return out


def sweep_stale() -> list[str]:
    """Delete what dead graders left: their namespaces, their uids' lock files (and any process
    still running as those uids); the names removed."""
    return sweep_namespaces() + sweep_locks()


def _tool(name: str) -> str:
    found = shutil.which(name) or shutil.which(name, path='/usr/sbin:/usr/bin:/sbin:/bin')
    if found is None:
        raise OSError(f'the sandbox needs `{name}`, which is not installed')
    return found


def _signal_of(returncode: int) -> int | None:
    if returncode < 0:
        return -returncode
    if 128 < returncode < 128 + signal.NSIG:
        return returncode - 128
    return None


def describe_exit(returncode: int | None, limits: Limits = DEFAULT_LIMITS,
                  stopped: bool = False) -> str:
    """One line on how the program ended, for a verdict; ``stopped``: the grader stopped it."""
    if returncode is None:
        return 'still running'
    if returncode == EXIT_SETUP:
        return 'the sandbox could not be set up, so the program never ran (why: its stderr)'
    if returncode == EXIT_EXEC:
        return 'could not be executed: the command was not found or is not executable'
    sig = _signal_of(returncode)
    if sig is None:
        return f'exited with status {returncode}'
    try:
        name = signal.Signals(sig).name
    except ValueError:
        name = f'signal {sig}'
    line = f'killed by {name}'
    if sig == signal.SIGXCPU:
        line += f': its CPU time limit ({limits.cpu_s:g} s) ran out'
    elif sig == signal.SIGXFSZ:
        line += f': it wrote past its file size limit ({limits.file_size_mb} MB)'
    elif stopped and sig in (signal.SIGTERM, signal.SIGKILL):
        line += ' (stopped by the grader)'
    return line


def _ppid(pid: str) -> int | None:
    try:
        with open(f'/proc/{pid}/stat', 'rb') as f:
            return int(f.read().rsplit(b')', 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return None


def _chown_back(root: Path, mode: int) -> None:
    """The scratch folder root's again, as it was handed over (its contents kept)."""
    os.lchown(root, 0, 0)
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            with contextlib.suppress(FileNotFoundError):
                os.lchown(os.path.join(folder, name), 0, 0)
    os.chmod(root, mode)


class Sandbox:
    """One run of one untrusted program; start() it, stop() or wait on it, close() it."""

    def __init__(self, netns: NetNamespace, scratch: Path, limits: Limits = DEFAULT_LIMITS,
                 readonly: Sequence[Path] = (), env: Mapping[str, str] | None = None,
                 hidden: Sequence[Path] = ()) -> None:
        if not isinstance(netns, NetNamespace) or netns.closed:
            raise ValueError(f'a Sandbox needs an open NetNamespace, not {netns!r}')
        if not isinstance(limits, Limits):
            raise ValueError(f'limits must be a Limits, not {limits!r}')
        scratch = Path(scratch)
        if not scratch.is_absolute() or not scratch.is_dir() or scratch.resolve() == Path('/'):
            raise ValueError(f'scratch {scratch} is not an absolute path to a folder')
        for path in [*readonly, *hidden]:
            if not Path(path).is_absolute() or not Path(path).exists():
                raise ValueError(f'{path} is not an absolute path that exists')
        env = dict(env or {})
        if not all(isinstance(k, str) and isinstance(v, str) and k and '=' not in k
                   for k, v in env.items()):
            raise ValueError('env must map variable names to strings')
        self.netns, self.scratch, self.limits = netns, scratch, limits
        self.readonly = [Path(p) for p in readonly]
        self.hidden = [*HIDDEN, *(str(p) for p in hidden)]
        self.env = {'PATH': f'{sys.prefix}/bin:/usr/local/bin:/usr/bin:/bin',
                    'LANG': 'C.UTF-8', 'HOME': str(scratch), 'TMPDIR': str(scratch),
                    'PYTHONUNBUFFERED': '1', 'PYTHONDONTWRITEBYTECODE': '1', **env}
        self._tools = (_tool('ip'), _tool('unshare'))
        self._mode = stat.S_IMODE(scratch.stat().st_mode)
        self._proc: subprocess.Popen | None = None
        self._jail: int | None = None
        self._stopped = self._closed = False
        self._lease = UidLease()
        self.uid = self._lease.uid

    def start(self, argv: Sequence[str], stdout: IO[bytes],
              stderr: IO[bytes]) -> subprocess.Popen:
        """Run ``argv`` in the sandbox; its stdout/stderr go to the files given."""
        if self._closed or self._proc is not None:
            raise RuntimeError('a Sandbox runs one program, once, until closed')
        if isinstance(argv, str) or not argv or not all(isinstance(a, str) and a for a in argv):
            raise ValueError(f'argv must be a non-empty list of strings, not {argv!r}')
        spec = JailSpec(argv=tuple(argv), env=self.env, uid=self.uid,
                        scratch=str(self.scratch), readonly=tuple(map(str, self.readonly)),
                        hidden=tuple(self.hidden), limits=self.limits)
        ip, unshare = self._tools
        command = [ip, 'netns', 'exec', self.netns.name,
                   unshare, '--pid', '--ipc', '--uts', '--fork', '--kill-child', '--',
                   sys.executable, '-I', str(JAIL), spec.to_json()]
        self._proc = subprocess.Popen(
            command, stdin=subprocess.DEVNULL, stdout=stdout, stderr=stderr, cwd='/',
            env={'PATH': '/usr/sbin:/usr/bin:/sbin:/bin', 'LANG': 'C.UTF-8'},
            start_new_session=True)     # the grader's Ctrl-C is the grader's to handle
        return self._proc

    @property
    def process(self) -> subprocess.Popen | None:
        return self._proc

    def _jail_pid(self) -> int | None:
        """The jail's host pid: the child of `unshare` (valid while unshare is unreaped)."""
        proc = self._proc
        if self._jail is None and proc is not None and proc.returncode is None:
            for entry in os.listdir('/proc'):
                if entry.isdigit() and _ppid(entry) == proc.pid:
                    self._jail = int(entry)
                    break
        return self._jail

    def _signal(self, sig: int) -> None:
        """``sig`` to the jail (it forwards SIGTERM to all), else to unshare (it kills its
        child as it dies)."""
        proc = self._proc
        if proc is None or proc.poll() is not None:
            return
        jail_pid = self._jail_pid()
        try:
            if jail_pid is not None and _ppid(str(jail_pid)) == proc.pid:
                os.kill(jail_pid, sig)
            else:
                proc.send_signal(sig)
        except ProcessLookupError:
            pass

    def stop(self, grace: float = 1.0) -> None:
        """SIGTERM, then after ``grace`` SIGKILL, everything it started (idempotent); after it
        no process of the sandbox's uid is left on the host."""
        proc = self._proc
        if proc is None:
            return
        if proc.poll() is None:
            self._stopped = True
            self._signal(signal.SIGTERM)
            try:
                proc.wait(grace)
            except subprocess.TimeoutExpired:
                self._kill(proc)
        kill_all_of(self.uid)
        self._wait_jail_gone()

    def _kill(self, proc: subprocess.Popen) -> None:
        """SIGKILL the program's processes, so that the jail reports it so; the jail itself
        only if it does not end then (it is still setting up, say)."""
        kill_all_of(self.uid)
        for sig_to in (self._signal, lambda _sig: proc.kill()):
            try:
                proc.wait(2.0)
                return
            except subprocess.TimeoutExpired:
                sig_to(signal.SIGKILL)
        proc.wait()

    def _wait_jail_gone(self, timeout: float = 5.0) -> None:
        """A killed unshare leaves its jail to die on its own: wait until it has."""
        jail_pid, deadline = self._jail, time.monotonic() + timeout
        while jail_pid is not None and time.monotonic() < deadline:
            try:
                with open(f'/proc/{jail_pid}/stat', 'rb') as f:
                    state = f.read().rsplit(b')', 1)[1].split()[0]
            except (FileNotFoundError, ProcessLookupError, IndexError):
                return
            if state in (b'Z', b'X'):
                return
            time.sleep(0.01)

    def describe_exit(self, returncode: int | None) -> str:
        """One line on how the program ended (the grader quotes it in verdicts)."""
        return describe_exit(returncode, self.limits, self._stopped)

    def close(self) -> None:
        """stop(), then the scratch folder back to root (kept) and the uid released."""
        if self._closed:
            return
        self._closed = True
        try:
            try:
                self.stop()
            except BaseException:           # Ctrl-C mid-stop, say: no grace left
                self._signal(signal.SIGKILL)
                if self._proc is not None:
                    self._proc.kill()
                kill_all_of(self.uid)
                raise
        finally:
            try:
                if self._proc is not None:
                    _chown_back(self.scratch, self._mode)
            finally:
                self._lease.release()

    def __enter__(self) -> Sandbox:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
