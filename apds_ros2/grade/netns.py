"""A network namespace per case (loopback only), and a listening socket made inside it while
the grader stays in its own: the program reaches that one endpoint and nothing else."""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import socket
import subprocess
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

PREFIX = 'apds-grade'
NETNS_DIR = Path('/run/netns')
CLONE_NEWNET = 0x40000000
TAG = re.compile(r'[a-z0-9][a-z0-9-]{0,31}')
STALE = re.compile(rf'{PREFIX}-(\d+)-{TAG.pattern}')

T = TypeVar('T')
_libc = ctypes.CDLL(None, use_errno=True)


def ip(*args: str) -> subprocess.CompletedProcess[str]:
    """One `ip` command; its stderr is the error if it fails."""
    tool = shutil.which('ip')
    if tool is None:
        raise OSError('the `ip` command (iproute2) is not installed')
    done = subprocess.run([tool, *args], capture_output=True, text=True, timeout=30)
    if done.returncode != 0:
        raise OSError(f'ip {" ".join(args)}: {done.stderr.strip() or done.returncode}')
    return done


def _setns(fd: int) -> None:
    if _libc.setns(fd, CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f'setns: {os.strerror(err)}')


def in_namespace(path: str, make: Callable[[], T]) -> T:
    """``make()`` run on a short-lived thread that has entered the namespace at ``path``; the
    calling thread never leaves its own (a socket keeps the namespace it was made in)."""
    result: list[T] = []
    failure: list[BaseException] = []

    def run() -> None:
        try:
            own = os.open('/proc/thread-self/ns/net', os.O_RDONLY | os.O_CLOEXEC)
            try:
                target = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
                try:
                    _setns(target)
                    try:
                        result.append(make())
                    finally:
                        _setns(own)
                finally:
                    os.close(target)
            finally:
                os.close(own)
        except BaseException as exc:   # handed to the caller's thread
            failure.append(exc)

    thread = threading.Thread(target=run, name='apds-grade-setns', daemon=True)
    thread.start()
    thread.join()
    if failure:
        raise failure[0]
    return result[0]


class NetNamespace:
    """A real `ip netns` namespace, named for this process and a tag, with only `lo`, up."""

    def __init__(self, tag: str) -> None:
        if not isinstance(tag, str) or not TAG.fullmatch(tag):
            raise ValueError(f'namespace tag {tag!r}: lowercase letters, digits and dashes, '
                             'at most 32')
        self.name = f'{PREFIX}-{os.getpid()}-{tag}'
        self.path = str(NETNS_DIR / self.name)
        if os.path.exists(self.path):
            raise OSError(f'network namespace {self.name} exists already')
        self._closed = False
        ip('netns', 'add', self.name)
        try:
            ip('-n', self.name, 'link', 'set', 'lo', 'up')
        except BaseException:
            self.close()
            raise

    @property
    def closed(self) -> bool:
        return self._closed

    def listen(self, host: str = '127.0.0.1', port: int = 3000,
               backlog: int = 128) -> socket.socket:
        """A TCP socket listening on host:port inside this namespace (the caller owns it)."""
        if self._closed:
            raise OSError(f'network namespace {self.name} is closed')

        def make() -> socket.socket:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind((host, port))
                sock.listen(backlog)
            except BaseException:
                sock.close()
                raise
            return sock

        return in_namespace(self.path, make)

    def close(self) -> None:
        """Delete the namespace (idempotent); sockets made in it keep it alive until closed."""
        if self._closed:
            return
        self._closed = True
        if os.path.exists(self.path):
            ip('netns', 'del', self.name)

    def __enter__(self) -> NetNamespace:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f'NetNamespace({self.name!r}{", closed" if self._closed else ""})'


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_namespaces() -> list[str]:
    """Delete the apds-grade-<pid>-* namespaces whose pid is dead; their names."""
    if not NETNS_DIR.is_dir():
        return []
    removed = []
    for entry in sorted(NETNS_DIR.iterdir()):
        match = STALE.fullmatch(entry.name)
        if match and not _alive(int(match.group(1))):
            ip('netns', 'del', entry.name)
            removed.append(entry.name)
    return removed


def namespaces() -> list[str]:
    """The apds-grade namespaces present now (any owner)."""
    if not NETNS_DIR.is_dir():
        return []
    return sorted(e.name for e in NETNS_DIR.iterdir() if e.name.startswith(f'{PREFIX}-'))
