"""The jail: root and PID 1 of a fresh pid namespace (inside the case's network namespace), it
builds the program's filesystem, drops to the sandbox's uid, forks the program and waits.

Standard library only and run as a script (``python -I jail.py SPEC``): it is the one piece
that runs as root beside untrusted code, so it imports nothing of the project. Whatever fails
before the program runs is one line on stderr and EXIT_SETUP: never an unconfined program.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import resource
import signal
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields

EXIT_SETUP = 125     # the jail could not confine the program, so it never ran
EXIT_EXEC = 127      # confined, but the command could not be executed
SAY = 'apds-grade jail: '
# Emptied for the program (an empty read-only tmpfs each); /run covers /run/lock and the
# host's sockets (dbus, databases), /var/run is a link to it.
HIDDEN = ('/tmp', '/var/tmp', '/run', '/root', '/home')

MS_RDONLY, MS_NOSUID, MS_NODEV, MS_NOEXEC = 0x1, 0x2, 0x4, 0x8
MS_REMOUNT, MS_BIND, MS_REC, MS_PRIVATE = 0x20, 0x1000, 0x4000, 0x40000
CLONE_NEWNS = 0x20000
PR_SET_NO_NEW_PRIVS = 38
SYS_MOUNT_SETATTR = 442          # the same number on every architecture that has it
AT_FDCWD, AT_RECURSIVE = -100, 0x8000
MOUNT_ATTR_RDONLY, MOUNT_ATTR_NOSUID = 0x1, 0x2


@dataclass(frozen=True)
class Limits:
    """What one run of a program may use; each an rlimit but shm_mb (its /dev/shm's size)."""

    cpu_s: float = 600.0       # RLIMIT_CPU (SIGXCPU beyond, SIGKILL a second later)
    memory_mb: int = 2048      # RLIMIT_AS
    processes: int = 64        # RLIMIT_NPROC: per uid, and every sandbox has a uid of its own
    open_files: int = 256      # RLIMIT_NOFILE
    file_size_mb: int = 64     # RLIMIT_FSIZE (its stdout/stderr files too)
    shm_mb: int = 64           # size of its private /dev/shm

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            kind = float if f.name == 'cpu_s' else int
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or (kind is int and not isinstance(value, int)) or not value > 0:
                raise ValueError(f'Limits.{f.name} must be a positive {kind.__name__}, '
                                 f'not {value!r}')


DEFAULT_LIMITS = Limits()


@dataclass(frozen=True)
class JailSpec:
    """Everything the jail needs, passed to it as one JSON argument."""

    argv: tuple[str, ...]
    env: Mapping[str, str]
    uid: int
    scratch: str
    readonly: tuple[str, ...] = ()
    hidden: tuple[str, ...] = HIDDEN
    limits: Limits = field(default_factory=Limits)

    def to_json(self) -> str:
        return json.dumps({**asdict(self), 'env': dict(self.env)}, sort_keys=True)


class SpecError(ValueError):
    """A spec the jail refuses: the reason is one line."""


def _paths(value: object, key: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(p, str) for p in value):
        raise SpecError(f'{key} must be a list of paths')
    for path in value:
        if not os.path.isabs(path) or '\0' in path or os.path.normpath(path) == '/':
            raise SpecError(f'{key}: {path!r} is not an absolute path below /')
    return tuple(os.path.normpath(p) for p in value)


def parse_spec(text: str) -> JailSpec:
    """The spec in ``text``, checked whole; SpecError says the first thing wrong."""
    try:
        raw = json.loads(text)
    except ValueError as exc:
        raise SpecError(f'not JSON: {exc}') from None
    if not isinstance(raw, dict):
        raise SpecError('not a JSON object')
    want = {f.name for f in fields(JailSpec)}
    if set(raw) != want:
        missing, extra = sorted(want - set(raw)), sorted(set(raw) - want)
        raise SpecError(f'keys: missing {missing}, unknown {extra}')
    argv, env, uid = raw['argv'], raw['env'], raw['uid']
    if not isinstance(argv, list) or not argv \
            or not all(isinstance(a, str) and a and '\0' not in a for a in argv):
        raise SpecError('argv must be a non-empty list of non-empty strings')
    if not isinstance(env, dict) or not all(
            isinstance(k, str) and isinstance(v, str) and k and '=' not in k
            and '\0' not in k + v for k, v in env.items()):
        raise SpecError('env must map names to strings')
    if isinstance(uid, bool) or not isinstance(uid, int) or not 0 < uid < 2**31 - 1:
        raise SpecError(f'uid must be a positive integer (not root), not {uid!r}')
    limits = raw['limits']
    if not isinstance(limits, dict) or set(limits) != {f.name for f in fields(Limits)}:
        raise SpecError(f'limits must have exactly {[f.name for f in fields(Limits)]}')
    try:
        checked = Limits(**limits)
    except ValueError as exc:
        raise SpecError(str(exc)) from None
    if not isinstance(raw['scratch'], str):
        raise SpecError('scratch must be a path')
    (scratch,) = _paths([raw['scratch']], 'scratch')
    return JailSpec(argv=tuple(argv), env=env, uid=uid, scratch=scratch,
                    readonly=_paths(raw['readonly'], 'readonly'),
                    hidden=_paths(raw['hidden'], 'hidden'), limits=checked)


# ---- the filesystem ---------------------------------------------------------------------

_libc = ctypes.CDLL(None, use_errno=True)


class _MountAttr(ctypes.Structure):
    _fields_ = [('attr_set', ctypes.c_uint64), ('attr_clr', ctypes.c_uint64),
                ('propagation', ctypes.c_uint64), ('userns_fd', ctypes.c_uint64)]


def _check(rc: int, what: str) -> None:
    if rc != 0:
        err = ctypes.get_errno()
        raise OSError(err, f'{what}: {os.strerror(err)}')


def _mount(source: str | None, target: str, fstype: str | None, flags: int,
           data: str | None = None) -> None:
    def enc(text: str | None) -> bytes | None:
        return None if text is None else text.encode()

    _check(_libc.mount(enc(source), enc(target), enc(fstype), ctypes.c_ulong(flags),
                       enc(data)), f'mount {target}')


def _under(path: str, root: str) -> bool:
    return path == root or path.startswith(root.rstrip('/') + '/')


def _all_read_only() -> None:
    """Every mount of this namespace read-only and nosuid, in one call where the kernel has it,
    else mount by mount."""
    attr = _MountAttr(MOUNT_ATTR_RDONLY | MOUNT_ATTR_NOSUID, 0, 0, 0)
    rc = _libc.syscall(ctypes.c_long(SYS_MOUNT_SETATTR), ctypes.c_long(AT_FDCWD), b'/',
                       ctypes.c_long(AT_RECURSIVE), ctypes.byref(attr),
                       ctypes.c_long(ctypes.sizeof(attr)))
    if rc == 0:
        return
    with open('/proc/self/mountinfo') as info:
        lines = info.read().splitlines()
    for line in lines:
        parts = line.split()
        target = parts[4].encode().decode('unicode_escape')
        keep = {'nodev': MS_NODEV, 'noexec': MS_NOEXEC}
        flags = sum(v for k, v in keep.items() if k in parts[5].split(','))
        _mount(None, target, None, MS_REMOUNT | MS_BIND | MS_RDONLY | MS_NOSUID | flags)


def _mountpoint(target: str, like: int, hidden: Sequence[str]) -> None:
    """Make ``target`` exist (a folder, or a file if ``like`` is one) inside the tmpfs that
    hid it; outside the hidden folders it exists already."""
    if os.path.lexists(target) or not any(_under(target, h) for h in hidden):
        return
    os.makedirs(os.path.dirname(target), mode=0o755, exist_ok=True)
    if os.path.isdir(f'/proc/self/fd/{like}'):
        os.mkdir(target, 0o755)
    else:
        os.close(os.open(target, os.O_CREAT | os.O_WRONLY | os.O_CLOEXEC, 0o644))


def _chown_tree(root: str, uid: int) -> None:
    os.lchown(root, uid, uid)
    os.chmod(root, 0o700)
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            os.lchown(os.path.join(folder, name), uid, uid)


def confine(spec: JailSpec) -> None:
    """The program's filesystem, in a mount namespace of the jail's own: everything
    read-only, the hidden folders empty, a private /dev/shm, each read-only path bound back
    at its own path, the scratch folder writable (and the uid's)."""
    if os.getpid() != 1 or os.geteuid() != 0:
        raise OSError('the jail runs as root and PID 1 of its own pid namespace only')
    _check(_libc.unshare(CLONE_NEWNS), 'unshare(CLONE_NEWNS)')
    _mount(None, '/', None, MS_REC | MS_PRIVATE)
    _mount('proc', '/proc', 'proc', MS_NOSUID | MS_NODEV | MS_NOEXEC, 'hidepid=2')
    scratch = os.path.realpath(spec.scratch)
    if not os.path.isdir(scratch) or scratch == '/':
        raise OSError(f'scratch {spec.scratch} is not a folder')
    readonly = sorted({os.path.realpath(p) for p in spec.readonly}, key=len)
    for path in readonly:
        if not os.path.exists(path):
            raise OSError(f'read-only path {path} does not exist')
    # Hidden folders inside another (a submissions folder in a repository under /tmp or
    # /home) are hidden again once the read-only paths are bound back, which reveals them.
    hidden: list[str] = []
    nested: list[str] = []
    for path in sorted({os.path.realpath(p) for p in spec.hidden}, key=len):
        if os.path.isdir(path):
            (nested if any(_under(path, h) for h in hidden) else hidden).append(path)
    # Staged before anything hides them: a bind from /proc/self/fd/N needs no visible path.
    staged = {p: os.open(p, os.O_PATH | os.O_CLOEXEC) for p in [*readonly, scratch]}
    try:
        _chown_tree(scratch, spec.uid)
        _all_read_only()
        for path in hidden:
            _mount('tmpfs', path, 'tmpfs', MS_NOSUID | MS_NODEV, 'mode=0755,size=1m')
        if os.path.isdir('/dev/shm'):
            _mount('tmpfs', '/dev/shm', 'tmpfs', MS_NOSUID | MS_NODEV,
                   f'mode=1777,size={spec.limits.shm_mb}m')
        for path in [*readonly, scratch]:
            if path == scratch:
                for inner in nested:
                    if os.path.isdir(inner):       # bound back with a read-only path
                        _mount('tmpfs', inner, 'tmpfs', MS_NOSUID | MS_NODEV,
                               'mode=0755,size=1m')
                        hidden.append(inner)
            _mountpoint(path, staged[path], hidden)
            _mount(f'/proc/self/fd/{staged[path]}', path, None, MS_BIND | MS_REC)
            ro = 0 if path == scratch else MS_RDONLY
            _mount(None, path, None, MS_REMOUNT | MS_BIND | MS_NOSUID | MS_NODEV | ro)
        for path in hidden:
            _mount(None, path, None, MS_REMOUNT | MS_BIND | MS_RDONLY | MS_NOSUID | MS_NODEV)
    finally:
        for fd in staged.values():
            os.close(fd)


# ---- the program ------------------------------------------------------------------------

def _rlimits(limits: Limits) -> dict[int, tuple[int, int]]:
    cpu = max(1, math.ceil(limits.cpu_s))
    mb = 1024 * 1024
    return {resource.RLIMIT_CPU: (cpu, cpu + 1),
            resource.RLIMIT_AS: (limits.memory_mb * mb,) * 2,
            resource.RLIMIT_NPROC: (limits.processes,) * 2,
            resource.RLIMIT_NOFILE: (limits.open_files,) * 2,
            resource.RLIMIT_FSIZE: (limits.file_size_mb * mb,) * 2,
            resource.RLIMIT_CORE: (0, 0)}


def _become_program(spec: JailSpec) -> None:
    """In the forked child: limits, the uid with no groups and no new privileges, exec."""
    for sig in range(1, signal.NSIG):
        if sig not in (signal.SIGKILL, signal.SIGSTOP):
            with contextlib.suppress(OSError, ValueError):
                signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_SETMASK, [])
    try:
        os.closerange(3, resource.getrlimit(resource.RLIMIT_NOFILE)[1])   # before the cap
        for which, value in _rlimits(spec.limits).items():
            resource.setrlimit(which, value)
        os.setgroups([])
        os.setresgid(spec.uid, spec.uid, spec.uid)
        os.setresuid(spec.uid, spec.uid, spec.uid)
        _check(_libc.prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0), 'PR_SET_NO_NEW_PRIVS')
        if os.getresuid() != (spec.uid,) * 3 or os.getgroups() or os.getgid() != spec.uid:
            raise OSError('the uid did not stick')
        os.chdir(spec.scratch)
    except OSError as exc:
        _say(f'setup failed: {exc}')
        os._exit(EXIT_SETUP)
    try:
        os.execvpe(spec.argv[0], list(spec.argv), dict(spec.env))
    except OSError as exc:
        _say(f'cannot execute {spec.argv[0]}: {exc.strerror}')
    os._exit(EXIT_EXEC)


def _supervise(child: int) -> int:
    """As PID 1: reap every orphan, forward termination to the whole namespace, and return the
    program's status (128 + signal for a signal); exiting kills whatever is left."""
    def forward(signum: int, _frame: object) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(-1, signum)

    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, forward)
    while True:
        pid, status = os.wait()
        if pid == child:
            code = os.waitstatus_to_exitcode(status)
            return 128 - code if code < 0 else code


def _say(message: str) -> None:
    os.write(2, (SAY + ' '.join(message.split()) + '\n').encode(errors='replace'))


def main(args: Sequence[str] | None = None) -> int:
    args = sys.argv[1:] if args is None else list(args)
    try:
        if len(args) != 1:
            raise SpecError('usage: jail.py SPEC_JSON')
        spec = parse_spec(args[0])
    except SpecError as exc:
        _say(f'bad spec: {exc}')
        return EXIT_SETUP
    try:
        confine(spec)
        child = os.fork()
    except OSError as exc:
        _say(f'setup failed: {exc}')
        return EXIT_SETUP
    if child == 0:
        _become_program(spec)
    return _supervise(child)


if __name__ == '__main__':
    sys.exit(main())
