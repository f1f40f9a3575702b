"""``./apds report BAG...`` on bags crafted with rosbags' Writer (bagcraft.py): a whole bag
reads back as its record and rebuilds the report the live pipeline writes from the same run;
every kind of bad bag is refused with one line naming it, exit 2, and nothing written."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import bagcraft
import pytest
from bagcraft import Recording, make, recording_of, serialize, write

from apds_ros2 import constants as c
from apds_ros2.analysis.comparison import optimal_comparison
from apds_ros2.ecs.results import results_json
from apds_ros2.replay import topics as tp
from apds_ros2.replay.runs import load_run
from apds_ros2.report.build import write_report
from apds_ros2.system.offline import OfflineOptions, run_offline
from apds_ros2.tools import cli

pytestmark = pytest.mark.unit

GRAPH = {'format': 'apds-graph/1', 'captured_by': 'apds_recorder', 'nodes': [],
         'other_nodes': ['/apds_recorder'], 'edges': [], 'sim_time': 0.3, 'mode': 'lockstep'}


@pytest.fixture(scope='module')
def runs() -> dict[str, dict]:
    """The offline runs (the lockstep simulator's results, unrounded as the live demo has
    them) the bags are made of."""
    return {name: run_offline(OfflineOptions(scenario=scenario, algorithm=alg))
            for name, scenario, alg in (('FCFS', 'single', 'FCFS'), ('EDF', 'single', 'EDF'),
                                        ('other', 'two_in_turn', 'FCFS'))}


@pytest.fixture(scope='module')
def recordings(runs: dict[str, dict]) -> dict[str, Recording]:
    out = {name: recording_of(json.loads(results_json(r)), name if name != 'other' else 'FCFS')
           for name, r in runs.items()}
    out['FCFS'].custom['apds.graph'] = json.dumps(GRAPH, indent=1, sort_keys=True)
    return out


@pytest.fixture(scope='module')
def bags(tmp_path_factory: pytest.TempPathFactory,
         recordings: dict[str, Recording]) -> dict[str, Path]:
    root = tmp_path_factory.mktemp('bags')
    return {name: write(rec, root / f'bag-{name}') for name, rec in recordings.items()}


def report(capsys: pytest.CaptureFixture, *argv: object) -> tuple[int, str, str]:
    status = cli.main(['report', *map(str, argv)])
    out, err = capsys.readouterr()
    return status, out, err


def test_a_bag_reads_back_as_the_record_it_holds(bags, runs):
    run = load_run(bags['FCFS'])
    assert run.algorithm == 'FCFS'
    assert run.record_text == results_json(runs['FCFS'])        # the very text, byte for byte
    assert run.graph == GRAPH
    assert run.run['scenario'] == 'single'
    assert load_run(bags['EDF']).graph is None


def test_the_report_from_bags_is_the_live_pipelines(bags, runs, tmp_path, capsys):
    """The folder the live demo writes from the same runs' results (unrounded, with the
    optimum from them), file for file; the records written as sim-<ALG>.json."""
    live = tmp_path / 'live'
    by_alg = {alg: runs[alg] for alg in ('FCFS', 'EDF')}
    write_report(live, by_alg, plots=False, graph=GRAPH, optimal=optimal_comparison(
        by_alg, 'table', OfflineOptions(scenario='single')))
    status, out, err = report(capsys, bags['FCFS'], bags['EDF'], '--no-plots', '--out',
                              tmp_path / 'from-bags')
    assert (status, err) == (0, '')
    mine = tmp_path / 'from-bags'
    for name in ('results.json', 'table.md', 'table.csv', 'graph.json'):
        assert (mine / name).read_bytes() == (live / name).read_bytes(), name
    for alg in by_alg:
        assert (mine / f'sim-{alg}.json').read_text() == results_json(runs[alg])
    assert 'OPTIMAL' in json.loads((mine / 'results.json').read_text())['optimal']
    assert f'report: {mine}/report.md' in out and 'optimum on the table model' in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ['from-bags', 'live']


# --- bad bags: each spoils a copy of a good one ----------------------------------------------
def _copy(bags: dict[str, Path], root: Path, name: str = 'FCFS') -> Path:
    return Path(shutil.copytree(bags[name], root / f'copy-{name}'))


def _file(folder: Path, name: str, text: str) -> Path:
    """``folder`` (made if need be) with the file ``name`` written (none for '')."""
    folder.mkdir(exist_ok=True)
    if name:
        (folder / name).write_text(text)
    return folder


def _meta(bag: Path, edit: Callable[[dict], None]) -> Path:
    import yaml
    doc = yaml.safe_load((bag / 'metadata.yaml').read_text())
    edit(doc['rosbag2_bagfile_information'])
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(doc))
    return bag


def _mcap(bag: Path) -> Path:
    return next(bag.glob('*.mcap'))


def _unlinked(bag: Path) -> Path:
    _mcap(bag).unlink()
    return bag


def _cut(bag: Path) -> Path:
    data = _mcap(bag).read_bytes()
    _mcap(bag).write_bytes(data[:len(data) // 2])         # mid-chunk: no footer, no summary
    return bag


def _no_summary(bag: Path) -> Path:
    """The same messages rewritten as an MCAP with no summary section (as a writer that
    never closed its file, then had a footer appended, leaves it)."""
    from mcap.reader import make_reader
    from mcap.writer import IndexType, Writer
    path = _mcap(bag)
    with path.open('rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = list(reader.iter_messages(log_time_order=False))
    with path.open('wb') as f:
        w = Writer(f, index_types=IndexType.NONE, repeat_channels=False, repeat_schemas=False,
                   use_chunking=False, use_statistics=False, use_summary_offsets=False)
        w.start(profile='ros2', library='test')
        for s in summary.schemas.values():
            w.register_schema(s.name, s.encoding, s.data)
        for ch in summary.channels.values():
            w.register_channel(ch.topic, ch.message_encoding, ch.schema_id, ch.metadata)
        for _, ch, m in messages:
            w.add_message(ch.id, m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
    return bag


def _spoiled(recordings: dict[str, Recording], root: Path,
             spoil: Callable[[Recording], None], name: str = 'FCFS') -> Path:
    rec = recordings[name].copy()
    spoil(rec)
    return write(rec, root / f'spoiled-{name}')


def _event(rec: Recording, kind: str, **changes: object) -> None:
    """The record's ``kind`` event on /ecs/events changed (or, with drop=True, gone)."""
    events = rec.record['events']
    i = next(i for i, e in enumerate(events) if e['kind'] == kind)
    stamp, _ = rec.messages[c.EVENTS][i]
    if changes.pop('drop', False):
        del rec.messages[c.EVENTS][i]
        return
    e = {**events[i], **changes}
    rec.messages[c.EVENTS][i] = (stamp, serialize(make(
        tp.SIM_EVENT, kind=bagcraft.KINDS[e['kind']], package_id=e['package_id'],
        topic=e['topic'], reason=e['reason'], detail=e['detail'], time=e['time'],
        vehicle=e.get('vehicle', 0)), tp.SIM_EVENT))


def _sample(rec: Recording, topic: str, k: int, value: float | None) -> None:
    if value is None:
        del rec.messages[topic][k]
    else:
        rec.messages[topic][k] = (rec.messages[topic][k][0],
                                  serialize(make(tp.FLOAT64, data=value), tp.FLOAT64))


def _stale_queue(rec: Recording) -> None:
    """The last /request still holds the delivered package."""
    p = rec.record['packages'][0]
    stamp, _ = rec.messages[c.REQUEST][-1]
    rec.messages[c.REQUEST][-1] = (stamp, serialize(bagcraft.queue(rec.record['time'], [p]),
                                                    tp.PACKAGE_QUEUE))


def _retype(rec: Recording) -> None:
    rec.types[c.REQUEST] = 'std_msgs/msg/String'
    rec.messages[c.REQUEST] = [(0, serialize(make('std_msgs/msg/String', data='[]'),
                                             'std_msgs/msg/String'))]


def _custom(key: str, value: str | None) -> Callable[[Recording], None]:
    def edit(rec: Recording) -> None:
        if value is None:
            del rec.custom[key]
        else:
            rec.custom[key] = value
    return edit


def _no_results_message(rec: Recording) -> None:
    rec.messages[c.RESULTS] = []


BAD: dict[str, tuple[Callable[..., list[Path]], str]] = {
    'no such folder': (lambda b, r, root: [root / 'nowhere'], 'no such folder'),
    'a folder with no metadata.yaml': (lambda b, r, root: [_file(root / 'empty', '', '')],
                                       'not a rosbag2 bag: it has no metadata.yaml'),
    'metadata.yaml not YAML': (
        lambda b, r, root: [_file(_copy(b, root), 'metadata.yaml', 'a: [1,')],
        'metadata.yaml does not parse'),
    "metadata.yaml not rosbag2's": (
        lambda b, r, root: [_file(_copy(b, root), 'metadata.yaml', '{bag: 1}')],
        'is not rosbag2 bagfile information'),
    'rosbag2 version 8': (
        lambda b, r, root: [_meta(_copy(b, root), lambda i: i.update(version=8))],
        'is rosbag2 version 8; this reader reads version 9'),
    'the MCAP file missing': (lambda b, r, root: [_unlinked(_copy(b, root))],
                              'named by metadata.yaml is missing'),
    'the MCAP file cut mid-chunk': (lambda b, r, root: [_cut(_copy(b, root))],
                                    'is truncated or damaged'),
    'no summary': (lambda b, r, root: [_no_summary(_copy(b, root))], 'has no summary'),
    'fewer messages than metadata.yaml says': (
        lambda b, r, root: [_meta(_copy(b, root), lambda i: [
            t.update(message_count=t['message_count'] + 1)
            for t in i['topics_with_message_count']
            if t['topic_metadata']['name'] == c.X_POSITION])],
        '/AGVxPosition has 685 messages in bag-FCFS.mcap (its summary\'s statistics), fewer '
        'than the 686 metadata.yaml says were recorded: the file is truncated'),
    'another robot: no apds.format': (
        lambda b, r, root: [_spoiled(r, root, _custom('apds.format', None))],
        'not a bag of this system: its metadata.yaml has no custom_data apds.format'),
    'another robot: /request a std_msgs/String': (
        lambda b, r, root: [_spoiled(r, root, _retype)],
        'not a bag of this system: /request is std_msgs/msg/String, here it is '
        'apds_interfaces/msg/PackageQueue'),
    'no /ecs/results': (lambda b, r, root: [_spoiled(r, root, lambda x: x.drop(c.RESULTS))],
                        '/ecs/results was not recorded (the simulator\'s record of the run: '
                        'the run did not end while recording)'),
    'an empty /ecs/results': (lambda b, r, root: [_spoiled(r, root, _no_results_message)],
                              '/ecs/results holds no message: the run did not end'),
    'no pose samples': (lambda b, r, root: [_spoiled(r, root, lambda x: x.drop(c.X_POSITION))],
                        '/AGVxPosition was not recorded'),
    'no /ecs/events': (lambda b, r, root: [_spoiled(r, root, lambda x: x.drop(c.EVENTS))],
                       '/ecs/events was not recorded'),
    'the recording stopped early': (
        lambda b, r, root: [_spoiled(r, root, _custom(
            'apds.recorder', '{"dropped": 0, "stopped": "no space left on device"}'))],
        'the recording stopped early (no space left on device)'),
    'a pose sample not the trace': (
        lambda b, r, root: [_spoiled(r, root, lambda x: _sample(x, c.Y_POSITION, 200, 1.5))],
        'disagrees with what the bag recorded: /AGVyPosition sample 200 is 1.5'),
    'a pose sample lost': (
        lambda b, r, root: [_spoiled(r, root, lambda x: _sample(x, c.DISPLACEMENT, 9, None))],
        '/displacement has 684 samples, the record\'s trace 685 steps'),
    'a drop-off at another time': (
        lambda b, r, root: [_spoiled(r, root, lambda x: _event(x, 'delivered', time=60.0))],
        'package 1 delivered at 60 s on /ecs/events, the record says 68.3 s'),
    'a drop-off not on /ecs/events': (
        lambda b, r, root: [_spoiled(r, root, lambda x: _event(x, 'delivered', drop=True))],
        'the record has package 1 delivered at 68.3 s; /ecs/events has no such event'),
    'a pick-up of a package not in the record': (
        lambda b, r, root: [_spoiled(r, root, lambda x: _event(x, 'picked_up', package_id=7))],
        'package 7 picked up at'),
    'the last queue holds a delivered package': (
        lambda b, r, root: [_spoiled(r, root, _stale_queue)],
        'the last /request queue (t = 68.4 s) holds package 1, which the record says arrived '
        'at 0 s and was dropped off at 68.3 s'),
    'two bags of one algorithm': (lambda b, r, root: [b['FCFS'], _copy(b, root)],
                                  'a second bag of FCFS'),
    'scenarios mixed': (lambda b, r, root: [b['EDF'], b['other']],
                        "a run of the scenario 'two_in_turn'"),
}


@pytest.mark.parametrize('case', list(BAD))
def test_a_bad_bag_is_refused_in_one_line_and_nothing_is_written(case, bags, recordings,
                                                                 tmp_path, capsys):
    make_bags, words = BAD[case]
    root = tmp_path / 'bags'
    root.mkdir()
    given = make_bags(bags, recordings, root)
    out = tmp_path / 'out' / 'report'
    status, stdout, err = report(capsys, *given, '--no-plots', '--out', out)
    assert status == 2, (case, stdout, err)
    assert err.count('\n') == 1 and err.startswith('./apds report: '), err
    assert words in err, err
    assert not (tmp_path / 'out').exists(), 'a refusal wrote something'


def test_out_is_never_overwritten_unasked_nor_the_bags(bags, tmp_path, capsys):
    out = tmp_path / 'report'
    out.mkdir()
    (out / 'mine.txt').write_text('keep')
    status, _, err = report(capsys, bags['FCFS'], '--no-plots', '--optimum', 'none',
                            '--out', out)
    assert status == 2 and 'exists and is not empty; --force replaces it' in err
    assert [p.name for p in out.iterdir()] == ['mine.txt']
    status, _, err = report(capsys, bags['FCFS'], '--out', bags['FCFS'].parent, '--force')
    assert status == 2 and 'holds the bag' in err
    status, _, err = report(capsys, bags['FCFS'], '--no-plots', '--optimum', 'none',
                            '--out', out, '--force')
    assert (status, err) == (0, '')
    assert not (out / 'mine.txt').exists() and (out / 'sim-FCFS.json').is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['report']   # nothing left beside


def test_a_scenario_not_shipped_gets_no_optimum_and_says_why(recordings, tmp_path, capsys):
    rec = recordings['EDF'].copy()
    run = json.loads(rec.custom['apds.run'])
    rec.custom['apds.run'] = json.dumps({**run, 'scenario': '/somewhere/mine.yaml'})
    bag = write(rec, tmp_path / 'bag')
    status, out, err = report(capsys, bag, '--no-plots', '--out', tmp_path / 'r')
    assert (status, err) == (0, '')
    assert "optimum: none (the scenario '/somewhere/mine.yaml' is not a shipped one" in out
    assert 'optimal' not in json.loads((tmp_path / 'r' / 'results.json').read_text())


def test_the_types_read_are_the_messages_the_simulator_sends():
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64, String

    from apds_interfaces.msg import PackageQueue, RunResults, SimEvent

    def name(cls: type) -> str:
        return f'{cls.__module__.split(".")[0]}/msg/{cls.__name__}'
    sent = {c.RESULTS: RunResults, c.EVENTS: SimEvent, c.REQUEST: PackageQueue,
            c.ALGORITHM: String, c.CLOCK: Clock, **{t: Float64 for t in tp.POSES}}
    assert {topic: name(cls) for topic, cls in sent.items()} == tp.TYPES
    assert (tp.KIND_PICKED_UP, tp.KIND_DELIVERED) == (SimEvent.KIND_PICKED_UP,
                                                      SimEvent.KIND_DELIVERED)
