"""--foxglove refused before anything starts, in one line, exit status 2: in lockstep (a
run over in seconds of wall time is no live view) and on a port another server holds, on
./apds run, demo and sim; and a port taken after that check fails the bring-up whole."""

from __future__ import annotations

import socket

import pytest

from apds_ros2.tools import cli


def refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert cli.main(argv) == 2
    out, err = capsys.readouterr()
    assert not out and len(err.strip().splitlines()) == 1, (out, err)
    return err.strip()


@pytest.mark.unit
@pytest.mark.parametrize('command', ['run', 'demo'])
def test_lockstep_is_refused_saying_why(command, capsys, tmp_path):
    err = refused([command, '--foxglove', *(['--out', str(tmp_path)] * (command == 'demo'))],
                  capsys)
    assert err.startswith(f'./apds {command}: --foxglove: the live view needs --mode realtime')
    assert 'record' in err
    assert not any(tmp_path.iterdir())           # nothing written


@pytest.mark.unit
@pytest.mark.parametrize('command', ['run', 'demo', 'sim'])
def test_a_port_in_use_is_refused_naming_it(command, capsys, tmp_path):
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        mode = [] if command == 'sim' else ['--mode', 'realtime']
        out = ['--out', str(tmp_path / 'demo')] if command == 'demo' else []
        err = refused([command, *mode, '--foxglove', '--foxglove-port', str(port), *out],
                      capsys)
    assert err.startswith(f'./apds {command}: --foxglove-port: cannot serve the live view on '
                          f'127.0.0.1:{port}: Address already in use')
    assert not (tmp_path / 'demo').exists()


@pytest.mark.graph
def test_a_port_taken_after_the_check_fails_the_bring_up_leaving_no_node(context, monkeypatch):
    """The port taken between the command's check and the node's start: the bring-up raises
    LiveViewError naming the address, and destroys every node it had made."""
    from apds_ros2.live.outlet import LiveViewError
    from apds_ros2.node_support import destroy_node
    from apds_ros2.system import bringup
    destroyed = []

    def destroy(node):
        destroyed.append(node.get_name())
        destroy_node(node)
    monkeypatch.setattr(bringup, 'destroy_node', destroy)
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        options = bringup.RunOptions(mode='realtime', foxglove=True, foxglove_port=port)
        with pytest.raises(LiveViewError, match=f'127.0.0.1:{port}: .*Address already in use'):
            bringup.ApdsSystem(options, context)
    assert sorted(destroyed) == sorted(['ecs_sim', 'agv', 'ss_fcfs', 'ss_edf', 'ds',
                                        'apds_lifecycle_manager'])
