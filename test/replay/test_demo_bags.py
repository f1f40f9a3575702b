"""THE test of issue 15's replay: ``./apds demo`` in lockstep records each algorithm's run
into its report folder (bag-FCFS/, bag-EDF/); ``./apds report`` on those bags alone writes the
same results, tables, records and graph, byte for byte. And a real bag cut short is refused."""

from __future__ import annotations

import contextlib
import io
import shutil
from pathlib import Path

import pytest

from apds_ros2.tools import cli

pytestmark = pytest.mark.system

SAME = ('results.json', 'table.md', 'table.csv', 'graph.json', 'sim-FCFS.json', 'sim-EDF.json')


def _apds(*argv: object) -> tuple[int, str]:
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        status = cli.main([str(a) for a in argv])
    return status, printed.getvalue()


@pytest.fixture(scope='module')
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One lockstep ./apds demo with its default bags, no pictures: two packages in turn,
    FCFS then EDF (Table 1 takes ~45 s with the bags on a loaded two-core machine; the
    suite's budget is tight, and the bytes are made the same way)."""
    out = tmp_path_factory.mktemp('demo') / 'demo'
    status, printed = _apds('demo', '--no-plots', '--mode', 'lockstep', '--scenario',
                            'two_in_turn', '--out', out)
    assert status == 0, printed
    return out


def test_the_report_from_the_demos_bags_is_the_demos_byte_for_byte(demo, tmp_path):
    other = tmp_path / 'other'
    status, printed = _apds('report', demo / 'bag-FCFS', demo / 'bag-EDF', '--no-plots',
                            '--out', other)
    assert status == 0, printed
    differ = [name for name in SAME if (other / name).read_bytes() != (demo / name).read_bytes()]
    assert not differ, f'not the demo\'s bytes: {differ}'
    assert 'the record agrees with the bag' in printed


def test_a_real_bag_cut_mid_file_is_refused(demo, tmp_path, capsys):
    bag = Path(shutil.copytree(demo / 'bag-FCFS', tmp_path / 'bag-FCFS'))
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])
    status = cli.main(['report', str(bag), '--out', str(tmp_path / 'r')])
    err = capsys.readouterr().err
    assert status == 2 and err.count('\n') == 1
    assert f'{bag}: the MCAP file {mcap.name} is truncated or damaged' in err
    assert not (tmp_path / 'r').exists()


def test_the_one_vehicle_demo_is_the_bytes_of_before_the_fleet(demo):
    """Issue 16: the fleet changed nothing of one vehicle: the lockstep simulator's records
    are the bytes the composition gave before the fleet existed (test/data)."""
    import hashlib
    import json
    golden = json.loads((Path(__file__).parents[1] / 'data' / 'one_vehicle_golden.json')
                        .read_text())['offline']
    for alg in ('FCFS', 'EDF'):
        digest = hashlib.sha256((demo / f'sim-{alg}.json').read_bytes()).hexdigest()
        assert digest == golden[f'two_in_turn/{alg}'], f'sim-{alg}.json changed'
