"""Issue 16's bad input on the command line: more vehicles than the road holds, overlapping
start poses, a cut of a host that is not there: one line naming the option and the problem,
exit status 2, nothing run (docs/fleet.md, "Bad input")."""

from __future__ import annotations

import pytest

from apds_ros2.tools import cli

pytestmark = pytest.mark.unit

OVERLAPPING = """vehicles: 2
starts: [{x: 52.5, y: 267.5, theta: 1.5708}, {x: 52.5, y: 250, theta: 1.5708}]
requests: [{at: 0, house: 1, delivery_time: 1, deadline: 100}]
end: {max_time: 500}
"""


def refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1, err
    return err


def test_more_vehicles_than_the_road_holds(capsys, tmp_path):
    err = refused(['demo', '--vehicles', '30', '--out', str(tmp_path / 'x')], capsys)
    assert '--vehicles:' in err and '30 vehicles are more than the road holds: at most 25' in err
    assert not (tmp_path / 'x').exists()
    assert 'must be an integer 1..32' in refused(['run', '--vehicles', '33'], capsys)


def test_overlapping_start_poses(capsys, tmp_path):
    path = tmp_path / 'overlap.yaml'
    path.write_text(OVERLAPPING)
    err = refused(['run', '--scenario', str(path)], capsys)
    assert err.startswith("./apds run: --scenario: ")
    assert "vehicles 1 and 2 start 17.5 ft apart" in err


def test_a_starts_list_of_the_wrong_length(capsys, tmp_path):
    path = tmp_path / 'short.yaml'
    path.write_text(OVERLAPPING.replace('vehicles: 2', 'vehicles: 3'))
    assert 'starts: must give one pose per vehicle: 2 for 3' in refused(
        ['run', '--scenario', str(path)], capsys)


def test_a_cut_of_no_host_or_without_hosts(capsys):
    assert "--cut: no host 'agv9'" in refused(['fleet', '--hosts', '--cut', 'agv9:1:1'], capsys)
    assert 'add --hosts' in refused(['fleet', '--cut', 'agv2:1:1'], capsys)
    assert 'is not HOST:AFTER:FOR' in refused(['fleet', '--cut', 'agv2'], capsys)
