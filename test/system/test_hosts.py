"""Simulated hosts (apds_ros2/system/hosts.py): real rclpy peers (test/kit/dds_peers.py) in
separate network namespaces reach each other across the bridge with SUBNET discovery and not
with LOCALHOST, a cut link stops them and a restored one lets them talk again, and nothing of
a network is left after it closes (or after its process died, once swept).

Every wait is on an event (a message heard, published after an instant), never on a speed."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from kit.waits import wait_until

from apds_ros2.grade.netns import ip
from apds_ros2.system import hosts
from apds_ros2.system.hosts import HostNetwork

pytestmark = pytest.mark.system

ROOT = Path(__file__).resolve().parents[2]
PEER = ROOT / 'test' / 'kit' / 'dds_peers.py'
DISCOVERY_S = 15.0          # a backstop for discovery and for the first messages


def _why_not() -> str | None:
    if os.geteuid() != 0:
        return 'network namespaces need root'
    if shutil.which('ip') is None:
        return '`ip` (iproute2) is not installed'
    return None


if _why_not():
    pytest.skip(_why_not(), allow_module_level=True)


class Peer:
    """A dds_peers.py process in a host; ``heard``: (seq, publisher's wall time) of each
    message its subscriber printed."""

    def __init__(self, net: HostNetwork, host: str, role: str, topic: str,
                 discovery: str = 'SUBNET') -> None:
        env = net.env(host)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery
        env['PYTHONUNBUFFERED'] = '1'
        self.ready = threading.Event()
        self.heard: list[tuple[int, float]] = []
        self.proc = subprocess.Popen(
            net.command(host, [sys.executable, str(PEER), role, topic]), env=env,
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
            text=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.strip() == 'ready':
                self.ready.set()
            elif line.strip():
                seq, sent = line.split()
                self.heard.append((int(seq), float(sent)))

    def heard_after(self, t: float) -> list[tuple[int, float]]:
        return [m for m in list(self.heard) if m[1] > t]

    def stop(self) -> None:
        """SIGINT, SIGKILL if it hangs in DDS's shutdown."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=5)


@pytest.fixture(scope='module')
def net() -> Iterator[HostNetwork]:
    with HostNetwork(['a', 'b'], tag='test') as network:
        yield network


@pytest.fixture
def peers() -> Iterator[list[Peer]]:
    started: list[Peer] = []
    yield started
    for p in started:
        p.stop()


def test_subnet_discovery_crosses_the_bridge_and_localhost_does_not(
        net: HostNetwork, peers: list[Peer]) -> None:
    subnet_sub = Peer(net, 'b', 'sub', 'hosts_subnet')
    local_sub_b = Peer(net, 'b', 'sub', 'hosts_local', discovery='LOCALHOST')
    local_sub_a = Peer(net, 'a', 'sub', 'hosts_local', discovery='LOCALHOST')
    peers += [subnet_sub, local_sub_b, local_sub_a,
              Peer(net, 'a', 'pub', 'hosts_subnet'),
              Peer(net, 'a', 'pub', 'hosts_local', discovery='LOCALHOST')]
    wait_until(lambda: len(subnet_sub.heard) >= 5, DISCOVERY_S, 'a -> b over the bridge')
    # LOCALHOST works within a host (a -> a), so its silence in b is the bridge's doing.
    wait_until(lambda: len(local_sub_a.heard) >= 5, DISCOVERY_S, 'a -> a on loopback')
    assert local_sub_b.ready.is_set()
    since = time.time()
    wait_until(lambda: subnet_sub.heard_after(since + 1.0), DISCOVERY_S, 'a second more')
    assert local_sub_b.heard == []


def test_a_cut_link_stops_the_messages_and_a_restored_one_brings_them_back(
        net: HostNetwork, peers: list[Peer]) -> None:
    sub = Peer(net, 'b', 'sub', 'hosts_cut')
    peers += [sub, Peer(net, 'a', 'pub', 'hosts_cut')]
    wait_until(lambda: len(sub.heard) >= 5, DISCOVERY_S, 'a -> b before the cut')
    net.cut('b')
    try:
        cut_at = time.time()
        time.sleep(3.0)
        restored_at = time.time()
    finally:
        net.restore('b')
    after = wait_until(lambda: sub.heard_after(restored_at), DISCOVERY_S, 'a -> b restored')
    lost = [m for m in sub.heard if cut_at < m[1] < restored_at]
    assert lost == [], 'best effort: what was sent while cut never arrives'
    before = [seq for seq, sent in sub.heard if sent <= cut_at]
    assert after[0][0] - before[-1] > 1, 'the messages of the cut are missing'


# ``HostNetwork.within`` (a node of the calling process on a host) works only in a process
# that has made no DDS participant before (Fast DDS takes the process's interfaces once):
# the supervisor's watcher is made so in a fresh ``./apds fleet`` process, and
# test/fleet/test_fleet_hosts.py's kills, timed by that watcher on host 'ss', exercise it.


def _root_links() -> list[str]:
    return sorted(line.split(':')[1].strip() for line in
                  ip('-o', 'link', 'show').stdout.splitlines())


def test_everything_goes_on_exit_and_on_an_exception() -> None:
    links = _root_links()
    with HostNetwork(['x', 'y'], tag='gone') as n:
        made = [n.namespace('x'), n.namespace('y'), n.switch]
        assert set(made) <= set(hosts.namespaces())
        shown = ip('-n', n.namespace('y'), '-o', '-4', 'addr', 'show', 'dev', 'eth0').stdout
        assert f'{n.address("y")}/24' in shown
        assert n.address('y') == f'10.{n.subnet}.0.2'
        left = subprocess.Popen(n.command('x', ['sleep', '60']))
    assert not set(made) & set(hosts.namespaces())
    assert left.wait(timeout=5) == -signal.SIGKILL, 'a process left in a host is killed'
    assert _root_links() == links, 'the root namespace is untouched'

    with pytest.raises(RuntimeError, match='inside'), HostNetwork(['x'], tag='boom') as n:
        made = [n.namespace('x'), n.switch]
        assert set(made) <= set(hosts.namespaces())
        raise RuntimeError('inside')
    assert not set(made) & set(hosts.namespaces())
    assert _root_links() == links


LEAK = """
import json, os
from apds_ros2.system.hosts import HostNetwork
n = HostNetwork(['x'], tag='leak').open()
print(json.dumps([n.namespace('x'), n.switch]), flush=True)
os._exit(0)
"""


def test_sweep_removes_what_a_dead_process_left(net: HostNetwork) -> None:
    env = {**os.environ, 'PYTHONPATH': os.pathsep.join([str(ROOT), os.environ.get(
        'PYTHONPATH', '')])}
    done = subprocess.run([sys.executable, '-c', LEAK], env=env, capture_output=True,
                          text=True, timeout=30, check=True)
    leaked = json.loads(done.stdout)
    assert set(leaked) <= set(hosts.namespaces())
    removed = hosts.sweep()
    assert set(leaked) <= set(removed)
    assert not set(leaked) & set(hosts.namespaces())
    assert net.namespace('a') in hosts.namespaces(), 'a live network is kept'


def test_the_api_checks_its_arguments(net: HostNetwork) -> None:
    assert net.command('a', ['true'])[1:] == ['netns', 'exec', net.namespace('a'), 'true']
    env = net.env('b', {'ROS_DOMAIN_ID': '42', 'ROS_STATIC_PEERS': '1.2.3.4'})
    assert env == {'ROS_DOMAIN_ID': '42', **hosts.HOST_ENV}
    assert hosts.pick_subnet([1, 2, 4]) == 3
    assert 3 in hosts._second_octets('inet 10.3.0.1/24') and \
        hosts._second_octets('10.0.0.0/8 dev x') == set(range(256))
    for bad in (['sw'], ['A'], ['a', 'a'], ['a-b'], ['x' * 16]):
        with pytest.raises(ValueError):
            HostNetwork(bad, tag='t')
    with pytest.raises(KeyError):
        net.address('zz')
    if not hosts.netem_available():
        with pytest.raises(OSError, match='netem'):
            net.loss('a', 5)
