"""The sandboxes' uids: one per sandbox from a pool, held by an flock on a lock file (the
kernel drops it if the grader dies), so RLIMIT_NPROC and kills by uid reach one sandbox."""

from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import time
from pathlib import Path

POOL = range(61000, 62000)
LOCK_DIR = Path('/run/apds-grade')


def _lock_path(uid: int) -> Path:
    return LOCK_DIR / f'uid-{uid}.lock'


def processes_of(uid: int) -> list[int]:
    """The host's processes whose real, effective, saved or fs uid is ``uid``."""
    found = []
    for entry in os.scandir('/proc'):
        if not entry.name.isdigit():
            continue
        try:
            with open(f'/proc/{entry.name}/status', 'rb') as status:
                for line in status:
                    if line.startswith(b'Uid:'):
                        if uid in {int(x) for x in line.split()[1:]}:
                            found.append(int(entry.name))
                        break
        except (FileNotFoundError, ProcessLookupError):
            continue
    return found


def kill_all_of(uid: int, timeout: float = 5.0) -> list[int]:
    """SIGKILL every process of ``uid`` until none is left; the pids it killed."""
    killed: list[int] = []
    deadline = time.monotonic() + timeout
    while pids := processes_of(uid):
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            except ProcessLookupError:
                pass
        if time.monotonic() > deadline:
            raise OSError(f'processes of uid {uid} survive SIGKILL: {pids}')
        time.sleep(0.01)
    return killed


def _try_lock(uid: int) -> int | None:
    """The locked fd of ``uid``'s lock file, or None if another holds it. The inode check
    covers a holder that unlinked the file between our open and our flock."""
    path = _lock_path(uid)
    fd = os.open(path, os.O_CREAT | os.O_RDWR | os.O_CLOEXEC, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        if os.stat(path).st_ino == os.fstat(fd).st_ino:
            return fd
    except (BlockingIOError, FileNotFoundError):
        pass
    os.close(fd)
    return None


class UidLease:
    """One uid of the pool, held until release()."""

    def __init__(self) -> None:
        self._fd: int | None = None
        LOCK_DIR.mkdir(mode=0o700, parents=True, exist_ok=True)
        for uid in POOL:
            fd = _try_lock(uid)
            if fd is None:
                continue
            if processes_of(uid):      # a leftover from a grader killed mid-run: skip it
                self._drop(uid, fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, f'{os.getpid()}\n'.encode())
            self.uid, self._fd = uid, fd
            return
        raise OSError(f'every uid of {POOL.start}-{POOL.stop - 1} is in use')

    @staticmethod
    def _drop(uid: int, fd: int) -> None:
        with contextlib.suppress(FileNotFoundError):
            _lock_path(uid).unlink()
        os.close(fd)

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        """Give the uid back (idempotent): unlinked while still locked, then unlocked."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            self._drop(self.uid, fd)


def sweep_locks() -> list[str]:
    """Remove the lock files nobody holds, first killing any process left with their uid."""
    if not LOCK_DIR.is_dir():
        return []
    removed = []
    for path in sorted(LOCK_DIR.glob('uid-*.lock')):
        try:
            uid = int(path.name[len('uid-'):-len('.lock')])
        except ValueError:
            continue
        fd = _try_lock(uid)
        if fd is not None:
            kill_all_of(uid)
            UidLease._drop(uid, fd)
            removed.append(path.name)
    return removed


def lock_files() -> list[str]:
    """The uid lock files present now (held or not)."""
    return sorted(p.name for p in LOCK_DIR.glob('uid-*.lock')) if LOCK_DIR.is_dir() else []
