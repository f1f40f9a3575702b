"""Recording a run as a rosbag2 (MCAP) bag (apds_ros2/record, docs/recording.md), read back
by readers that share no code with the writer: the `mcap` reader with mcap_ros2's decoder
(every message decoded with the definition stored in the bag), metadata.yaml checked field by
field against rosbag2's v9 layout, and rosbags' AnyReader as a second reader. One lockstep
run of the `single` scenario with --record, one without, shared by the module."""

from __future__ import annotations

import contextlib
import json
import struct
import subprocess
import time
from collections import defaultdict
from pathlib import Path

import pytest
import yaml

from apds_ros2 import constants as c
from apds_ros2.qos import qos_for
from apds_ros2.record.writer import qos_of

pytestmark = pytest.mark.system

SCENARIO = 'single'


def _run(tmp: Path, name: str, bag: Path | None, params: list[str] = ()) -> tuple[Path, float]:
    """One lockstep run of SCENARIO, recorded into ``bag``; its results file and wall s."""
    from apds_ros2.system.bringup import RunOptions, run_once
    from apds_ros2.system.description import PARAMETER_FILES, config_dir
    results = tmp / f'{name}.json'
    files = [str(config_dir() / f) for f in PARAMETER_FILES] + list(params)
    t0 = time.monotonic()
    run_once(RunOptions(scenario=SCENARIO, results_file=str(results), timeout=120.0,
                        record=str(bag) if bag else '', params_files=files))
    return results, time.monotonic() - t0


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('record')
    recorded, _ = _run(tmp, 'recorded', tmp / 'bag')
    plain, wall = _run(tmp, 'plain', None)
    return {'results': recorded, 'bag': tmp / 'bag', 'plain': plain, 'wall': wall}


def _mcap(bag: Path) -> Path:
    files = list(bag.glob('*.mcap'))
    assert len(files) == 1, files
    return files[0]


@pytest.fixture(scope='module')
def decoded(runs):
    """Every message of the bag, decoded by mcap_ros2 from the bag's own definitions."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with _mcap(runs['bag']).open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header, summary = reader.get_header(), reader.get_summary()
        messages = [(ch.topic, sch, ch, msg, value)
                    for sch, ch, msg, value in reader.iter_decoded_messages()]
    return header, summary, messages


def test_the_results_are_the_same_with_and_without_recording(runs):
    assert runs['results'].read_bytes() == runs['plain'].read_bytes()


def test_the_mcap_file_is_a_ros2_bag_every_message_decoded(runs, decoded):
    header, summary, messages = decoded
    assert header.profile == 'ros2'
    assert summary.statistics.message_count == len(messages) > 1000
    for schema in summary.schemas.values():
        assert schema.encoding == 'ros2msg'
        assert schema.name.count('/') == 2 and '/msg/' in schema.name
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        assert summary.schemas[channel.schema_id].name
    topics = {t for t, *_ in messages}
    # every topic with a publisher, the lockstep and infrastructure ones included
    assert {c.CLOCK, c.TICK, c.ACK, c.SS_READY, c.X_POSITION, c.REQUEST, c.RESULTS, c.CMD,
            c.X_VELOCITY, '/rosout', '/parameter_events'} <= topics


def test_metadata_yaml_follows_rosbag2_v9(runs, decoded):
    _, summary, messages = decoded
    info = yaml.safe_load((runs['bag'] / 'metadata.yaml').read_text())
    b = info['rosbag2_bagfile_information']
    assert b['version'] == 9 and b['storage_identifier'] == 'mcap'
    assert b['ros_distro'] == 'jazzy'
    name = _mcap(runs['bag']).name
    assert b['relative_file_paths'] == [name]
    stamps = [m.log_time for *_, m, _v in messages]
    assert b['starting_time'] == {'nanoseconds_since_epoch': min(stamps)}
    assert b['duration'] == {'nanoseconds': max(stamps) - min(stamps)}
    assert b['message_count'] == len(messages) == summary.statistics.message_count
    assert b['files'] == [{'path': name, 'starting_time': b['starting_time'],
                           'duration': b['duration'], 'message_count': len(messages)}]
    assert b['compression_format'] == '' and b['compression_mode'] == ''
    counts = defaultdict(int)
    for topic, *_ in messages:
        counts[topic] += 1
    by_topic = {e['topic_metadata']['name']: e for e in b['topics_with_message_count']}
    assert set(by_topic) == {ch.topic for ch in summary.channels.values()}
    for topic, entry in by_topic.items():
        meta = entry['topic_metadata']
        assert entry['message_count'] == counts[topic]
        assert meta['serialization_format'] == 'cdr'
        assert meta['type'].count('/') == 2
        assert meta['type_description_hash'].startswith('RIHS01_')
        assert len(meta['type_description_hash']) == len('RIHS01_') + 64
        qos = meta['offered_qos_profiles']
        assert isinstance(qos, list) and len(qos) == 1
        want = qos_of(qos_for(topic))
        assert qos[0]['durability'] == want.durability.name.lower()
        assert qos[0]['reliability'] == want.reliability.name.lower()
        assert qos[0]['history'] == want.history.name.lower()
        assert qos[0]['depth'] == want.depth
    assert by_topic[c.REQUEST]['topic_metadata']['offered_qos_profiles'][0]['durability'] \
        == 'transient_local'
    custom = b['custom_data']
    assert custom['apds.format'] == '1'
    assert json.loads(custom['apds.recorder']) == {'dropped': 0, 'stopped': None}
    run = json.loads(custom['apds.run'])
    assert run['mode'] == c.LOCKSTEP and run['scenario'] == SCENARIO
    assert set(run) == {'mode', 'scenario', 'algorithm', 'controller', 'direction_rule',
                        'turn_clock', 'real_time_factor'}
    graph = json.loads(custom['apds.graph'])
    assert {n['name'] for n in graph['nodes']} >= {c.SIM_NODE, c.AGV_NODE, c.DS_NODE,
                                                   c.MANAGER_NODE}


def test_type_hashes_equal_the_installed_and_rclpys(runs):
    """The RIHS01 written equals rosidl's (share/<pkg>/msg/<Type>.json) and the hash rclpy
    reports for the live publishers of the same types."""
    import rclpy
    from ament_index_python.packages import get_package_share_directory
    from rclpy.context import Context
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    from apds_interfaces.msg import PackageQueue, RunResults
    info = yaml.safe_load((runs['bag'] / 'metadata.yaml').read_text())
    written = {e['topic_metadata']['type']: e['topic_metadata']['type_description_hash']
               for e in info['rosbag2_bagfile_information']['topics_with_message_count']}
    for msgtype, digest in written.items():
        package, _, name = msgtype.split('/')
        doc = json.loads((Path(get_package_share_directory(package)) / 'msg'
                          / f'{name}.json').read_text())
        assert digest in {h['hash_string'] for h in doc['type_hashes']
                          if h['type_name'] == msgtype}, msgtype
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = Node('hash_probe', context=ctx)
        live = {'std_msgs/msg/Float64': Float64, 'rosgraph_msgs/msg/Clock': Clock,
                'apds_interfaces/msg/PackageQueue': PackageQueue,
                'apds_interfaces/msg/RunResults': RunResults}
        for i, (msgtype, cls) in enumerate(live.items()):
            node.create_publisher(cls, f'/hash_probe_{i}', 1)
            infos = node.get_publishers_info_by_topic(f'/hash_probe_{i}')
            assert str(infos[0].topic_type_hash) == written[msgtype]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_poses_are_the_trace_stamped_in_sim_time(runs, decoded):
    _, _, messages = decoded
    results = json.loads(runs['results'].read_text())
    trace = results['trace']
    columns = results['trace_columns']
    series = defaultdict(list)
    stamps = defaultdict(list)
    for topic, _s, _ch, msg, value in messages:
        series[topic].append(value)
        stamps[topic].append(msg.log_time)
    clocks = [v.clock.sec * 10**9 + v.clock.nanosec for v in series[c.CLOCK]]
    assert clocks[0] == 0                  # step 0 is in the bag
    assert clocks == [round(row[0] * 1e9) for row in trace]
    assert stamps[c.CLOCK] == clocks       # sim time, never wall time
    for topic, column in ((c.X_POSITION, 'x'), (c.Y_POSITION, 'y'),
                          (c.ANGLE_POSITION, 'theta'), (c.DISPLACEMENT, 'e')):
        i = columns.index(column)
        got = [round(v.data, 6) + 0.0 for v in series[topic]]
        assert got == [row[i] for row in trace], topic
    end = round(results['time'] * 1e9)
    everything = [m.log_time for *_, m, _v in messages]
    assert min(everything) >= 0 and max(everything) <= end
    for topic, s in stamps.items():
        assert s == sorted(s), topic


def test_the_record_on_ecs_results_is_the_results_file(runs, decoded):
    _, _, messages = decoded
    records = [v for t, *_, v in messages if t == c.RESULTS]
    assert len(records) == 1
    assert records[0].results_json == runs['results'].read_text()
    assert records[0].reason == json.loads(runs['results'].read_text())['end']['reason']


def test_a_second_reader_deserialises_everything(runs, decoded):
    """rosbags' AnyReader, with the types from the bag's own definitions."""
    from rosbags.highlevel import AnyReader
    _, _, messages = decoded
    with AnyReader([runs['bag']]) as reader:
        n = 0
        for conn, _stamp, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n += 1
        assert n == len(messages)
        clock = next(conn for conn in reader.connections if conn.topic == c.CLOCK)
        first = next(raw for _c, _t, raw in reader.messages(connections=[clock]))
        assert struct.unpack('<iI', first[4:12]) == (0, 0)


# --- a full disk, a blocked disk, refusals -------------------------------------------------
@pytest.fixture
def small_disk(tmp_path):
    """A 256 KiB tmpfs (the tests run as root): a bag of the run cannot fit in it."""
    disk = tmp_path / 'disk'
    disk.mkdir()
    subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=256k', 'tmpfs', str(disk)],
                   check=True)
    try:
        yield disk
    finally:
        subprocess.run(['umount', '-l', str(disk)], check=False)


def _consistent_or_gone(bag: Path) -> dict | None:
    """The bag's apds.recorder when a whole bag is left (its MCAP readable to the end and as
    many messages as metadata.yaml says), None when it was removed."""
    if not bag.exists():
        return None
    from mcap.reader import make_reader
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    with _mcap(bag).open('rb') as f:
        n = sum(1 for _ in make_reader(f).iter_messages())
    assert n == info['message_count']
    return json.loads(info['custom_data']['apds.recorder'])


def test_a_full_disk_loses_the_recording_not_the_run(runs, small_disk, tmp_path, capfd):
    bag = small_disk / 'bag'
    results, _ = _run(tmp_path, 'full', bag)
    log = capfd.readouterr().err
    assert results.read_bytes() == runs['plain'].read_bytes()
    assert 'recording stopped' in log and 'No space left on device' in log
    recorder = _consistent_or_gone(bag)
    if recorder is None:
        assert f'bag {bag} removed' in log
    else:
        assert 'No space left' in recorder['stopped'] and recorder['dropped'] > 0
    assert not list(small_disk.glob('**/*.tmp'))


# The writer's process with every write blocked (a disk that never answers).
_BLOCKED_CHILD = """
import sys, threading
from rosbags.rosbag2.storage_mcap import McapWriter
def blocked(self, connection, timestamp, data):
    threading.Event().wait(60)
    raise OSError(5, 'Input/output error')
McapWriter.write = blocked
from apds_ros2.record.child import main
sys.exit(main(sys.argv[1:]))
"""


def test_a_blocked_disk_loses_the_recording_not_the_pace(runs, tmp_path, capfd, monkeypatch):
    """Every write in the writer's process blocks: what waits in the recorder's process
    fills, the recording stops with its reason, the run keeps its pace and results, the
    stuck writer is killed and the bag removed at the end."""
    import sys

    from apds_ros2.record import writer as bag_writer
    monkeypatch.setattr(bag_writer, 'CHILD', [sys.executable, '-c', _BLOCKED_CHILD])
    monkeypatch.setattr(bag_writer, 'CLOSE_WAIT_S', 0.5)
    params = tmp_path / 'recorder.yaml'
    params.write_text('apds_recorder:\n  ros__parameters:\n    queue_limit: 2000\n')
    bag = tmp_path / 'bag'
    children = set(_children())
    results, wall = _run(tmp_path, 'blocked', bag, [str(params)])
    log = capfd.readouterr().err
    assert results.read_bytes() == runs['plain'].read_bytes()
    assert log.count('recording stopped') == 1 and 'the writer fell behind' in log
    assert f'bag {bag} removed' in log and not bag.exists()
    assert set(_children()) <= children       # the stuck writer is gone
    # at its usual pace: the plain run's wall time, plus the waits for the writer at the end
    assert wall < 2.0 * runs['wall'] + bag_writer.CLOSE_WAIT_S + 3.0


def _children() -> list[int]:
    """This process's child processes."""
    import os
    pid = os.getpid()
    return [int(p.name) for p in Path('/proc').iterdir() if p.name.isdigit()
            and _parent_of(p) == pid]


def _parent_of(proc: Path) -> int:
    try:
        return int((proc / 'stat').read_text().rpartition(')')[2].split()[1])
    except (OSError, ValueError, IndexError):
        return -1


def test_the_writer_dies_with_its_caller(tmp_path):
    """The caller killed outright: its writer process ends too (no orphan), and what is
    left claims to be no whole bag (no metadata.yaml)."""
    import os
    import signal
    import sys
    code = ('import sys, time\n'
            'from apds_ros2.record.writer import BagWriter\n'
            'w = BagWriter(sys.argv[1], queue_limit=100, log=print)\n'
            'print(w._child.pid, flush=True)\n'
            'time.sleep(60)\n')
    bag = tmp_path / 'bag'
    caller = subprocess.Popen([sys.executable, '-c', code, str(bag)], stdout=subprocess.PIPE,
                              text=True)
    child = int(caller.stdout.readline())
    caller.send_signal(signal.SIGKILL)
    caller.wait()
    deadline = time.monotonic() + 10
    while Path(f'/proc/{child}').exists() and time.monotonic() < deadline:
        with contextlib.suppress(ChildProcessError):
            os.waitpid(child, os.WNOHANG)
        time.sleep(0.05)
    assert not Path(f'/proc/{child}').exists() or _zombie(child)
    assert not (bag / 'metadata.yaml').exists()


def _zombie(pid: int) -> bool:
    with contextlib.suppress(OSError):
        return Path(f'/proc/{pid}/stat').read_text().rpartition(')')[2].split()[0] == 'Z'
    return True


@pytest.mark.parametrize('case', ['exists', 'parent is a file', 'empty'])
def test_record_refused_before_anything_starts(tmp_path, capsys, case):
    from apds_ros2.tools.cli import main
    target = {'exists': tmp_path, 'parent is a file': tmp_path / 'f' / 'bag',
              'empty': ''}[case]
    (tmp_path / 'f').write_text('')
    results = tmp_path / 'never.json'
    code = main(['run', '--scenario', SCENARIO, '--results', str(results),
                 '--record', str(target)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and '--record' in err[0], err
    assert not results.exists()


@pytest.mark.parametrize('command', ['sim', 'demo'])
def test_record_refused_on_sim_and_demo(tmp_path, capsys, command):
    """./apds sim --record into an existing folder; ./apds demo when something that is not a
    bag sits where its bag-<ALG> goes: one line, exit 2, nothing written."""
    from apds_ros2.tools.cli import main
    if command == 'sim':
        argv = ['sim', '--port', '0', '--duration', '1', '--record', str(tmp_path)]
    else:
        (tmp_path / 'bag-FCFS').write_text('not a bag')
        argv = ['demo', '--scenario', SCENARIO, '--algorithms', 'FCFS', '--out', str(tmp_path)]
    before = sorted(p.name for p in tmp_path.iterdir())
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert ('--record' if command == 'sim' else 'bag-FCFS') in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_sim_records_until_stopped_with_the_stopped_record(tmp_path, capfd):
    """./apds sim --record: stopped by --duration, the simulator's record goes out with reason
    'stopped' and is the bag's last /ecs/results; the bag is whole."""
    from rosbags.highlevel import AnyReader

    from apds_ros2.tools.cli import main
    bag = tmp_path / 'sim-bag'
    assert main(['sim', '--port', '0', '--duration', '2', '--record', str(bag)]) == 0
    assert 'stopped.' in capfd.readouterr().out
    assert _consistent_or_gone(bag) == {'dropped': 0, 'stopped': None}
    with AnyReader([bag]) as reader:
        records = [reader.deserialize(raw, conn.msgtype) for conn, _t, raw in reader.messages()
                   if conn.topic == c.RESULTS]
        topics = {conn.topic for conn in reader.connections}
    assert [r.reason for r in records] == ['stopped']
    assert json.loads(records[0].results_json)['mode'] == c.REALTIME
    assert {c.CLOCK, c.X_POSITION, c.REQUEST, c.ALGORITHM} <= topics
