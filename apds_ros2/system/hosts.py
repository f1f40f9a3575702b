"""Simulated hosts for the fleet: a network namespace per host, all joined by a bridge that
lives in a namespace of its own, so each node process of a run talks DDS across a real
(virtual) subnet instead of loopback, and a host's link can be cut and restored.

The root namespace is never touched: the bridge, the veth pairs and the addresses all live in
namespaces named ``apds-hosts-<pid>-<tag>-<host>`` (the bridge's ``...-sw``), so parallel runs
never meet and ``sweep()`` can delete what a dead process left behind. docs/hosts.md has the
layout and how to inspect it by hand.
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import re
import shutil
import signal
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TypeVar

from apds_ros2.grade.netns import NETNS_DIR, TAG, _alive, in_namespace, ip

T = TypeVar('T')

PREFIX = 'apds-hosts'
SWITCH = 'sw'                     # the bridge's namespace: <PREFIX>-<pid>-<tag>-sw
BRIDGE = 'br0'                    # the bridge device inside it
DEVICE = 'eth0'                   # each host's end of its veth pair
HOST = re.compile(r'[a-z][a-z0-9]{0,14}')   # a host name is also its bridge port's name
OURS = re.compile(rf'{PREFIX}-(\d+)-.+')
MULTICAST = '224.0.0.0/4'         # SPDP's 239.255.0.1 among them
# What a node process on a host needs: discovery beyond loopback, and UDP only (Fast DDS's
# shared-memory transport would carry the data between namespaces past the bridge, and a cut
# link would not stop it).
HOST_ENV = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
CLEARED_ENV = ('ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY', 'FASTRTPS_DEFAULT_PROFILES_FILE')


def pick_subnet(used: Iterable[int]) -> int:
    """The smallest n in 1..254 whose 10.n.0.0/24 is not in ``used`` (pure)."""
    taken = set(used)
    for n in range(1, 255):
        if n not in taken:
            return n
    raise OSError('no free 10.<n>.0.0/24 subnet for the hosts')


def _second_octets(text: str) -> set[int]:
    """The n of every 10.n.x.x address or route in ``ip -o`` output (pure)."""
    out = set()
    for word in re.findall(r'\b10\.\d+\.\d+\.\d+(?:/\d+)?', text):
        net = ipaddress.ip_network(word, strict=False)
        if net.prefixlen <= 8:
            out.update(range(256))          # a 10.0.0.0/8 covers every n
        else:
            out.add(int(word.split('.')[1]))
    return out


def namespaces() -> list[str]:
    """The apds-hosts namespaces present now (any owner)."""
    if not NETNS_DIR.is_dir():
        return []
    return sorted(e.name for e in NETNS_DIR.iterdir() if e.name.startswith(f'{PREFIX}-'))


def _used_subnets() -> set[int]:
    """The 10.n subnets of the root namespace (addresses, routes) and of live networks of
    ours, so a run's subnet collides with nothing the machine routes."""
    used = _second_octets(ip('-o', '-4', 'addr', 'show').stdout)
    used |= _second_octets(ip('-4', 'route', 'show', 'table', 'all').stdout)
    for name in namespaces():
        with contextlib.suppress(OSError):   # deleted meanwhile
            used |= _second_octets(ip('-n', name, '-o', '-4', 'addr', 'show').stdout)
    return used


def _kill_inside(name: str) -> None:
    """SIGKILL what still runs in namespace ``name`` (it would keep a dead network alive)."""
    try:
        pids = ip('netns', 'pids', name).stdout.split()
    except OSError:
        return
    for pid in pids:
        with contextlib.suppress(ProcessLookupError, ValueError):
            os.kill(int(pid), signal.SIGKILL)


def _delete(name: str) -> None:
    _kill_inside(name)
    if (NETNS_DIR / name).exists():
        ip('netns', 'del', name)


def sweep() -> list[str]:
    """Delete the apds-hosts-<pid>-* namespaces whose pid is dead (a run killed before its
    exit); their names. A veth pair goes with its namespaces, so no link is left."""
    removed = []
    for name in namespaces():
        match = OURS.fullmatch(name)
        if match and not _alive(int(match.group(1))):
            _delete(name)
            removed.append(name)
    return removed


def netem_available() -> bool:
    """Whether ``tc`` is installed and the kernel has netem (``loss`` needs both)."""
    return shutil.which('tc') is not None and os.path.isdir('/sys/module/sch_netem')


class HostNetwork:
    """One namespace per host on a bridged 10.<n>.0.0/24; see the module docstring.

    ``with HostNetwork(['sim', 'agv1'], tag='fleet') as net:`` then
    ``Popen(net.command('agv1', argv), env=net.env('agv1'))``. Everything is removed on exit,
    on an exception too; processes still running in a host are killed then."""

    def __init__(self, hosts: Sequence[str], tag: str) -> None:
        hosts = list(hosts)
        if not isinstance(tag, str) or not TAG.fullmatch(tag):
            raise ValueError(f'tag {tag!r}: lowercase letters, digits and dashes, at most 32')
        if not hosts or len(hosts) > 250:
            raise ValueError('between 1 and 250 hosts')
        for h in hosts:
            if not isinstance(h, str) or not HOST.fullmatch(h) or h in (SWITCH, BRIDGE):
                raise ValueError(f'host {h!r}: a lowercase letter, then letters or digits, '
                                 f'at most 15, not {SWITCH!r} or {BRIDGE!r}')
        if len(set(hosts)) != len(hosts):
            raise ValueError(f'hosts repeat: {hosts}')
        self.hosts = hosts
        self.tag = tag
        self.base = f'{PREFIX}-{os.getpid()}-{tag}'
        self.switch = f'{self.base}-{SWITCH}'
        self.subnet = 0                      # n of 10.n.0.0/24, set by open()
        self._made: list[str] = []
        self._open = False

    def namespace(self, host: str) -> str:
        """The host's namespace name (``ip netns exec`` takes it)."""
        self._known(host)
        return f'{self.base}-{host}'

    def address(self, host: str) -> str:
        """The host's IPv4 address, 10.<n>.0.<k> (k: its place in ``hosts``, from 1)."""
        self._known(host)
        return f'10.{self.subnet}.0.{self.hosts.index(host) + 1}'

    def command(self, host: str, argv: Sequence[str]) -> list[str]:
        """``argv`` run in the host's namespace. ``ip netns exec`` execs in place: the pid
        is the program's own, so signals and ``os.wait4`` reach it directly."""
        tool = shutil.which('ip') or 'ip'
        return [tool, 'netns', 'exec', self.namespace(host), *argv]

    def env(self, host: str, base: Mapping[str, str] | None = None) -> dict[str, str]:
        """``base`` (default os.environ, ROS_DOMAIN_ID kept) with what DDS on a host needs:
        SUBNET discovery, UDP only, no static peers or profile of the caller's."""
        self._known(host)
        out = dict(os.environ if base is None else base)
        for key in CLEARED_ENV:
            out.pop(key, None)
        out.update(HOST_ENV)
        return out

    def within(self, host: str, make: Callable[[], T]) -> T:
        """``make()`` run inside the host, for a node of this process (the supervisor's
        watcher): on a thread that entered the host's namespace, with ``env(host)``'s
        variables in os.environ meanwhile (rcl and Fast DDS read them as the node is made).
        Sockets and threads made then stay in the host; the caller's thread never moves."""
        path = str(NETNS_DIR / self.namespace(host))
        saved = {k: os.environ.get(k) for k in (*HOST_ENV, *CLEARED_ENV)}
        os.environ.update(HOST_ENV)
        for key in CLEARED_ENV:
            os.environ.pop(key, None)
        try:
            return in_namespace(path, make)
        finally:
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value

    def cut(self, host: str) -> None:
        """The host's bridge port down: nothing reaches it or leaves it until ``restore``."""
        ip('-n', self.switch, 'link', 'set', 'dev', self._port(host), 'down')

    def restore(self, host: str) -> None:
        """The host's bridge port up again."""
        ip('-n', self.switch, 'link', 'set', 'dev', self._port(host), 'up')

    def loss(self, host: str, percent: float) -> None:
        """Lose ``percent`` of the packets each way on the host's link (netem); 0 clears it.
        OSError when ``tc`` or netem is missing (netem_available())."""
        if not 0 <= percent <= 100:
            raise ValueError('percent in 0..100')
        if not netem_available():
            raise OSError('packet loss needs `tc` and the kernel module sch_netem')
        tc = shutil.which('tc') or 'tc'
        for ns, dev in ((self.switch, self._port(host)), (self.namespace(host), DEVICE)):
            if percent == 0:
                ip('netns', 'exec', ns, tc, 'qdisc', 'del', 'dev', dev, 'root')
            else:
                ip('netns', 'exec', ns, tc, 'qdisc', 'replace', 'dev', dev, 'root',
                   'netem', 'loss', f'{percent:g}%')

    def open(self) -> HostNetwork:
        """Make the namespaces, the bridge, the links and the addresses (``__enter__``)."""
        if self._open:
            return self
        self._open = True
        try:
            self.subnet = pick_subnet(_used_subnets())
            self._add(self.switch)
            # No IGMP snooping: with no querier on the segment it could stop forwarding
            # SPDP's multicast once its group entries age out.
            ip('-n', self.switch, 'link', 'add', 'name', BRIDGE, 'type', 'bridge',
               'mcast_snooping', '0')
            ip('-n', self.switch, 'link', 'set', 'dev', BRIDGE, 'up')
            for host in self.hosts:
                self._host(host)
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        """Delete every namespace made (idempotent); the veth pairs and the bridge go with
        them. Processes still in a host are killed first."""
        failures = []
        while self._made:
            try:
                _delete(self._made.pop())
            except OSError as exc:           # the others are deleted all the same
                failures.append(exc)
        self._open = False
        if failures:
            raise failures[0]

    def _add(self, name: str) -> None:
        if (NETNS_DIR / name).exists():
            raise OSError(f'network namespace {name} exists already')
        ip('netns', 'add', name)
        self._made.append(name)
        ip('-n', name, 'link', 'set', 'lo', 'up')

    def _host(self, host: str) -> None:
        ns = self.namespace(host)
        self._add(ns)
        # Made inside the switch's namespace, its peer straight into the host's.
        ip('-n', self.switch, 'link', 'add', 'name', host, 'type', 'veth',
           'peer', 'name', DEVICE, 'netns', ns)
        ip('-n', self.switch, 'link', 'set', 'dev', host, 'master', BRIDGE)
        ip('-n', self.switch, 'link', 'set', 'dev', host, 'up')
        ip('-n', ns, 'addr', 'add', f'{self.address(host)}/24', 'dev', DEVICE)
        ip('-n', ns, 'link', 'set', 'dev', DEVICE, 'multicast', 'on', 'up')
        # Multicast out of eth0 (no default route here): SPDP's announcements.
        ip('-n', ns, 'route', 'add', MULTICAST, 'dev', DEVICE)

    def _port(self, host: str) -> str:
        self._known(host)
        if not self._open:
            raise OSError('the host network is not open')
        return host

    def _known(self, host: str) -> None:
        if host not in self.hosts:
            raise KeyError(f'no host {host!r}; hosts: {self.hosts}')

    def __enter__(self) -> HostNetwork:
        return self.open()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = f'10.{self.subnet}.0.0/24' if self._open else 'closed'
        return f'HostNetwork({self.base!r}, {self.hosts}, {state})'
