"""The command line's one refusal path and one scenario lookup: every ``./apds`` command
answers a bad argument with one line on stderr naming the option and the problem, and exit
status 2, before it starts anything (no file written, no traceback); every command that takes
``--scenario`` takes the same names."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from apds_ros2.ecs.config import DEFAULT_SCENARIO, SCENARIO_DIR, scenario_path, shipped_scenarios
from apds_ros2.tools import cli, sim
from apds_ros2.tools.options import CommandLineError

ROOT = Path(__file__).resolve().parents[2]
BAD_YAML = 'end: {max_time: 10}\nrequests: [{at: 1, house: 9, delivery_time: 1, deadline: 5}]\n'

# (command line, what the one line must name). Each would start a run, a simulator, a
# benchmark or a soak if it were not refused.
BAD = [
    ('demo --scenario nope', '--scenario'),
    ('demo --scenario {bad}', '--scenario'),
    ('demo --mode realtime --rtf -1', '--rtf'),
    ('demo --rtf 5000', '--rtf'),
    ('demo --rtf x', '--rtf'),
    ('demo --mode fast', '--mode'),
    ('demo --algorithms FCFS,XYZ', '--algorithms'),
    ('demo --algorithms ,', '--algorithms'),
    ('demo --optimum best', '--optimum'),
    ('demo --controller pid', '--controller'),
    ('demo --turn-clock wall', '--turn-clock'),
    ('demo --executor multi', '--executor'),
    ('demo --seed one', '--seed'),
    ('demo --out {file}/sub', '--out'),
    ('demo --bogus', '--bogus'),
    ('run --mode realtime --rtf -1', '--rtf'),
    ('run --vehicles 0', '--vehicles'),
    ('fleet --cut agv2', '--cut'),
    ('fleet --hosts --cut agv9:1:1', '--cut'),
    ('fleet --vehicles 40', '--vehicles'),
    ('run --rtf nan', '--rtf'),
    ('run --rtf inf', '--rtf'),
    ('run --scenario nope.yaml', '--scenario'),
    ('run --scenario {bad}', '--scenario'),
    ('run --algorithm SJF', '--algorithm'),
    ('run --results {dir}', '--results'),
    ('run --results /proc/1/nope/r.json', '--results'),
    ('run --no-sim --results r.json', '--results'),
    ('sim --scenario nope', '--scenario'),
    ('sim --rtf 0', '--rtf'),
    ('sim --rtf 5000', '--rtf'),
    ('sim --port 70000', '--port'),
    ('sim --port x', '--port'),
    ('sim --duration -1', '--duration'),
    ('sim --algorithm SJF', '--algorithm'),
    ('sim --results {dir}', '--results'),
    ('bridge --url ftp://x', '--url'),
    ('bridge --timeout 0', '--timeout'),
    ('bridge --poll-period -1', '--poll-period'),
    ('bridge --controller pid', '--controller'),
    ('grade --cases 0 x.py', '--cases'),
    ('grade --timeout 0 x.py', '--timeout'),
    ('grade --apds --command true', '--apds'),
    ('report --optimum best {dir}', '--optimum'),
    ('report {dir} --out {file}', '--out'),
    ('report {dir} --out {dir}', '--out'),
    ('report --bogus {dir}', '--bogus'),
    ('experiment --workloads 0', '--workloads'),
    ('experiment --packages -3', '--packages'),
    ('experiment --slack-min 800', '--slack-max'),
    ('experiment --jobs 0', '--jobs'),
    ('experiment --model exact', '--model'),
    ('experiment --out {file}/sub', '--out'),
    ('epsilon --pairs 10/7', '--pairs'),
    ('epsilon --pairs ,', '--pairs'),
    ('epsilon --noise nan', '--noise'),
    ('epsilon --duration 0', '--duration'),
    ('epsilon --turn-clock wall', '--turn-clock'),
    ('bench nope', 'nope'),
    ('bench --out {file}/sub', '--out'),
    ('soak --packages 0', '--packages'),
    ('soak --gap -1', '--gap'),
    ('soak --ros --kill 30ds', '--kill'),
    ('soak --ros --kill -5:ds', '--kill'),
    ('soak --ros --scenario nope', '--scenario'),
    ('soak --kill-every 15', '--kill-every'),
    ('soak --json {dir}', '--json'),
    ('soak --controller pid', '--controller'),
    ('flood --requests 0', '--requests'),
    ('flood --threads 65', '--threads'),
    ('flood --rtf 500', '--rtf'),
    ('flood --json /proc/1/nope/f.json', '--json'),
]


@pytest.fixture
def where(tmp_path, monkeypatch) -> dict[str, str]:
    """An empty working folder (nothing may appear in it) and the names the table uses."""
    work = tmp_path / 'work'
    work.mkdir()
    monkeypatch.chdir(work)
    (tmp_path / 'a_file').write_text('')
    (tmp_path / 'bad.yaml').write_text(BAD_YAML)
    (tmp_path / 'a_dir').mkdir()
    return {'file': str(tmp_path / 'a_file'), 'bad': str(tmp_path / 'bad.yaml'),
            'dir': str(tmp_path / 'a_dir'), 'work': str(work)}


def refused(line: str, where: dict[str, str], capsys) -> str:
    """Run ``./apds <line>`` in process; its one stderr line (exit 2, nothing written)."""
    argv = line.format(**where).split()
    status = cli.main(argv)
    out, err = capsys.readouterr()
    assert status == 2, (line, out, err)
    assert err.endswith('\n') and err.count('\n') == 1, (line, err)
    assert err.startswith(f'./apds {argv[0]}: ') and 'Traceback' not in err, err
    assert not list(Path(where['work']).iterdir()), f'{line} wrote {list(Path().iterdir())}'
    return err


@pytest.mark.unit
@pytest.mark.parametrize(('line', 'option'), BAD, ids=[line for line, _ in BAD])
def test_every_command_refuses_a_bad_argument_in_one_line(line, option, where, capsys):
    err = refused(line, where, capsys)
    assert option in err, err


@pytest.mark.unit
def test_each_command_of_the_table_is_in_it():
    """Every command but help is exercised above (a new command joins the table)."""
    assert {line.split()[0] for line, _ in BAD} == set(cli.COMMANDS) - {'help'}


@pytest.mark.unit
def test_the_lines_say_the_problem(where, capsys):
    assert refused('demo --scenario one_per_hous', where, capsys) == (
        "./apds demo: argument --scenario: no such file or shipped scenario: 'one_per_hous' "
        f'(shipped: {", ".join(shipped_scenarios())})\n')
    assert refused('run --mode realtime --rtf -1', where, capsys) == (
        './apds run: argument --rtf: must be a finite number > 0, got -1\n')
    assert refused('run --rtf 5000', where, capsys) == (
        './apds run: --rtf: must be between 0.001 and 1000, got 5000.0\n')
    assert refused('demo --scenario {bad}', where, capsys) == (
        f"./apds demo: --scenario: {where['bad']}: requests[0].house: track 'course' has no "
        'house 9 (houses: 1, 2, 3)\n')


@pytest.mark.unit
def test_an_unknown_command_is_one_line_too(capsys):
    assert cli.main(['nope']) == 2
    out, err = capsys.readouterr()
    assert (out, err) == ('', "./apds: unknown command 'nope'; ./apds help lists them\n")


# --- one scenario lookup --------------------------------------------------------------------
@pytest.mark.unit
def test_the_lookup_takes_a_name_a_file_or_nothing(tmp_path):
    assert scenario_path('') == DEFAULT_SCENARIO
    assert scenario_path('one_per_house') == SCENARIO_DIR / 'one_per_house.yaml'
    assert scenario_path('one_per_house.yaml') == SCENARIO_DIR / 'one_per_house.yaml'
    own = tmp_path / 'mine.yaml'
    own.write_text('end: {max_time: 5}\n')
    assert scenario_path(str(own)) == own
    assert 'interactive' in shipped_scenarios() and 'table1' in shipped_scenarios()
    for bad in ('nope', 'data/scenarios/table1', 'x' * 300, str(tmp_path)):
        with pytest.raises(ValueError, match='no such file or shipped scenario'):
            scenario_path(bad)


@pytest.mark.unit
@pytest.mark.parametrize('name', shipped_scenarios())
def test_every_command_with_a_scenario_takes_every_shipped_name(name):
    path = str(SCENARIO_DIR / f'{name}.yaml')
    demo = cli.demo_parser().parse_args(['--scenario', name, '--out', 'unused'])
    run = cli.run_parser().parse_args(['--scenario', name])
    simulator = sim.parser('./apds sim').parse_args(['--scenario', name])
    assert demo.scenario == run.scenario == simulator.scenario == path
    cli.run_options(demo, 'FCFS', 'unused/sim-FCFS.json', results_option='--out')   # checked


@pytest.mark.unit
def test_the_simulator_parameter_takes_the_names_too():
    from apds_ros2.ecs.config import PARAMETERS, checked_config
    values = {name: default for name, default, _ in PARAMETERS}
    cfg = checked_config({**values, 'scenario_file': 'one_per_house'})
    assert cfg.scenario_file == str(SCENARIO_DIR / 'one_per_house.yaml')
    from apds_ros2.system.composition import scenario_of
    assert scenario_of('one_per_house').name == 'one_per_house'


@pytest.mark.unit
def test_a_parser_refusal_is_an_exception_not_an_exit():
    with pytest.raises(CommandLineError, match='argument --rtf'):
        cli.run_parser().parse_args(['--rtf', '-2'])


# --- through a process, as a user types it --------------------------------------------------
@pytest.mark.system
@pytest.mark.parametrize('argv', [
    ['-m', 'apds_ros2.tools.cli', 'demo', '--scenario', 'one_per_hous'],
    ['-m', 'apds_ros2.tools.cli', 'run', '--mode', 'realtime', '--rtf', '-1'],
    ['-m', 'apds_ros2.tools.soak', '--ros', '--kill', '30ds'],
    ['-m', 'apds_ros2.tools.sim', '--port', '-1'],
    ['-m', 'apds_ros2.system.multiproc', '--kill', '3ds'],
], ids=['demo', 'run', 'soak-module', 'sim-module', 'multiproc'])
def test_a_refusal_in_a_process_is_one_line_and_status_2(argv, tmp_path):
    proc = subprocess.run([sys.executable, *argv], capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count('\n') == 1 and 'Traceback' not in proc.stderr, proc.stderr
    assert proc.stdout == '' and not list(tmp_path.iterdir())
