"""One reading of algorithm names (apds_ros2/algorithm.py), and every entry point using it:
the manager's /algorithm, scenario files, the ros_shim endpoint's /algorithm route, the bridge's
reading of the course simulator and the CLI's --algorithms. Pure: no ROS graph (the manager's
use of it over DDS: test_manager.py, and test/system/test_fuzz_topics.py -k algorithm)."""

from __future__ import annotations

import pytest

from apds_ros2 import constants as c
from apds_ros2.algorithm import MAX_CHARS, parse_algorithm
from apds_ros2.bridge import values as bridge_values
from apds_ros2.ecs.scenario import ScenarioError, parse_scenario
from apds_ros2.shim import protocol
from apds_ros2.tools import cli

pytestmark = pytest.mark.unit

ACCEPTED = [
    ('FCFS', c.FCFS), ('EDF', c.EDF), ('FIFO', c.FCFS), ('fifo', c.FCFS), ('edf', c.EDF),
    ('Fcfs', c.FCFS), ('eDf', c.EDF), (' EDF ', c.EDF), ('\tfcfs\r\n', c.FCFS),
    ('FIFO\n', c.FCFS), (' ' * 6 + 'EDF' + ' ' * 7, c.EDF),          # 16 characters in all
]
REFUSED = [
    ('', 'not one of'), ('LIFO', 'not one of'), ('EDFX', 'not one of'), ('F C F S', 'not one of'),
    ('"EDF"', 'not one of'), ('\x0bEDF', 'not one of'), ('EDF\x0c', 'not one of'),
    ('ＥＤＦ', 'not plain ASCII'), ('\ufb01fo', 'not plain ASCII'),
    ('\u3000EDF', 'not plain ASCII'),
    ('EDF\u200b', 'not plain ASCII'), ('\u00a0FCFS', 'not plain ASCII'),
    (' ' * 14 + 'EDF', 'characters, more than 16'), ('FCFS' * 5, 'characters, more than 16'),
]


def test_the_table():
    assert MAX_CHARS == 16
    for text, value in ACCEPTED:
        assert parse_algorithm(text) == (value, None), text
    for text, why in REFUSED:
        value, problem = parse_algorithm(text)
        assert value == '' and problem is not None and why in problem, (text, problem)
    assert parse_algorithm(None)[1] == 'not text but NoneType'
    assert parse_algorithm(3)[1] == 'not text but int'


def test_scenario_files_use_it():
    for text, value in ACCEPTED:
        s = parse_scenario({'end': {'max_time': 10}, 'algorithm': text,
                            'switches': [{'at': 1, 'algorithm': text}]})
        assert s.algorithm == value and s.switches[0].algorithm == value, text
    for text, _ in REFUSED:
        with pytest.raises(ScenarioError, match='algorithm: must be FCFS, EDF or FIFO'):
            parse_scenario({'end': {'max_time': 10}, 'algorithm': text})


def test_the_shim_route_uses_it():
    for text, value in ACCEPTED:
        assert protocol.algorithm_name(text) == value, text
    for text, why in REFUSED:
        with pytest.raises(protocol.ProtocolError, match='unknown algorithm') as err:
            protocol.algorithm_name(text)
        assert why in err.value.reason and err.value.status == 400, text


def test_the_bridge_uses_it():
    for text, value in ACCEPTED:
        assert bridge_values.parse_algorithm(text) == value, text
    for text, why in REFUSED:
        with pytest.raises(bridge_values.RefusedError, match=why):
            bridge_values.parse_algorithm(text)


def test_the_cli_uses_it(capsys):
    for text, why in REFUSED:
        if ',' in text or not text.strip():
            continue      # a blank entry of the comma list is skipped, not refused
        assert cli.main(['demo', '--algorithms', f'FCFS,{text}', '--out', '/nonexistent/never']
                        ) == 2
        err = capsys.readouterr().err
        assert why in err and err.startswith('./apds demo: --algorithms: '), text
