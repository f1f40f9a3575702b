"""The latency benchmark's analysis (bench/bench_latency.py) on made-up traces: it refuses a
run that recorded nothing or too little, in one line and exit 1, and its latencies and missed
periods are the ones the traces hold; and the trace (apds_ros2/latency_trace.py) reads back
what the nodes write."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from apds_ros2 import latency_trace as lt

pytestmark = pytest.mark.unit

STEP, RTF = 0.1, 2.0
PERIOD_NS = int(STEP / RTF * 1e9)            # 50 ms of wall time per sample
MS = 1_000_000


def _load():
    path = Path(__file__).resolve().parents[2] / 'bench' / 'bench_latency.py'
    spec = importlib.util.spec_from_file_location('bench_latency', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


bl = _load()


def traces(n: int, delay_ms: dict[int, float] | None = None, older: tuple[int, ...] = (),
           first: int = 0) -> tuple[dict, dict]:
    """n samples (step k at k periods, e = k / 100), and a reaction to each from ``first``
    on, 1 ms after it (``delay_ms`` per step otherwise); a step in ``older`` reacts on the
    sample before its own."""
    delay_ms = delay_ms or {}
    samples = [(k * PERIOD_NS, k, k / 100) for k in range(n)]
    reactions = []
    for k in range(first, n):
        done = k * PERIOD_NS + int(delay_ms.get(k, 1.0) * MS)
        used = k - 1 if k in older else k
        reactions.append((done, done - MS // 2, k * STEP, used / 100, int(k % 10 == 0)))
    return {lt.SAMPLE: samples}, {lt.COMMAND: reactions}


def results(n: int) -> dict:
    return {'time': (n - 1) * STEP, 'step': STEP}


def test_an_empty_record_fails():
    with pytest.raises(bl.NotRecordedError, match='no /displacement sample'):
        bl.analyse({}, {}, results(100), RTF)


def test_samples_with_no_reaction_of_the_agv_fail():
    sim, _ = traces(100)
    with pytest.raises(bl.NotRecordedError, match='no reaction of the AGV'):
        bl.analyse(sim, {}, results(100), RTF)


def test_fewer_samples_than_the_span_gives_fail():
    sim, agv = traces(100)
    sim[lt.SAMPLE] = [*sim[lt.SAMPLE][::2], sim[lt.SAMPLE][-1]]   # every other one lost
    with pytest.raises(bl.NotRecordedError, match='recorded 50 /displacement samples'):
        bl.analyse(sim, agv, results(100), RTF)


def test_an_agv_active_only_at_the_end_fails():
    sim, agv = traces(100, first=80)
    with pytest.raises(bl.NotRecordedError, match='AGV active late'):
        bl.analyse(sim, agv, results(100), RTF)


def test_reactions_on_values_never_sent_fail():
    sim, agv = traces(100)
    agv[lt.COMMAND] = [(*r[:3], r[3] + 0.005, r[4]) for r in agv[lt.COMMAND]]
    with pytest.raises(bl.NotRecordedError, match='matched to their samples'):
        bl.analyse(sim, agv, results(100), RTF)


def test_latencies_and_missed_periods_are_the_traces():
    # The AGV off the CPU for 70 ms at step 20: its reactions to 20 and 21 leave together.
    sim, agv = traces(100, delay_ms={10: 30.0, 20: 70.0, 21: 21.0}, older=(40,))
    a = bl.analyse(sim, agv, results(100), RTF)
    assert a['control_period_ms'] == 50.0
    assert a['samples'] == 99 and a['reactions'] == 99    # the last sample is not measured
    # 20: answered after 70 ms, late; 40: its reaction used sample 39, and sample 40 is
    # answered by the reaction to 41, 51 ms after it: late too.
    assert a['missed'] == 2 and a['missed_steps_first_20'] == [20, 40]
    assert a['stale_reactions'] == 1
    assert a['latency_ms']['max'] == pytest.approx(70.0)
    assert a['latency_ms']['p50'] == pytest.approx(1.0)
    # steps 0, 10, ..., 90 send a command; sample 40 is answered by the reaction to 41
    assert a['latency_sending_ms']['n'] == 9
    assert a['worst'][0]['step'] == 20 and a['worst'][0]['wait_ms'] == pytest.approx(69.5)


def test_main_says_what_was_not_recorded_in_one_line_and_exits_1(monkeypatch, capsys, tmp_path):
    def nothing(*_args):
        raise bl.NotRecordedError('recorded no reaction of the AGV')
    monkeypatch.setattr(bl, 'run', nothing)
    monkeypatch.setattr(bl, 'ensure_domain', lambda: 0)
    assert bl.main(['--quick', '--bringup', 'one', '--out', str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ['bench_latency: all nodes in one process: recorded no reaction of the AGV']
    assert not (tmp_path / 'latency.json').exists()


def test_the_trace_reads_back_what_was_written(tmp_path):
    path = tmp_path / 't.trace'
    trace = lt.LatencyTrace(str(path))
    trace.hold(lt.SAMPLE, 3, 0.1 + 0.2)
    trace.write(lt.COMMAND, 12, 0.30000000000000004, -1.5, 2)
    trace.hold(lt.SAMPLE, 4, -2.0)           # held: written on close
    trace.close()
    got = lt.read(path)
    assert [r[1:] for r in got[lt.SAMPLE]] == [(3, 0.1 + 0.2), (4, -2.0)]
    assert got[lt.COMMAND][0][1:] == (12, 0.30000000000000004, -1.5, 2)
    stamps = [got[lt.SAMPLE][0][0], got[lt.COMMAND][0][0], got[lt.SAMPLE][1][0]]
    assert stamps == sorted(stamps) and all(isinstance(s, int) for s in stamps)
