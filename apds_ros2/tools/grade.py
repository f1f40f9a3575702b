"""``./apds grade``: the spec's five test cases run against course programs, unmodified, each
case in a sandbox of its own and all of a program's cases side by side; a verdict, points of 55
and the evidence per case (docs/grading.md).

This process only prepares, launches and collects: each case is a process of its own
(``apds_ros2.grade.runner``) that owns its namespace, simulator and sandbox and always takes
them down; this one stops the case processes on Ctrl-C and sweeps what a killed grader left.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from apds_ros2.grade import cases as gc
from apds_ros2.grade.report import grade_record, table, write_grade, write_summary
from apds_ros2.grade.runner import CaseSpec, spec_json, wall_limit
from apds_ros2.tools.options import CommandLineError, command_parser, exit_guarded, positive

SHIM_NAME = 'ros_shim.py'
ROOT = Path(__file__).resolve().parents[2]
# The project's own APDS as a course program would run: the bridge and the nodes in one
# process, talking ros_shim HTTP to http://localhost:3000 (the source first on the path, so a
# worktree sharing another's build runs its own code). With the tracking controller: the
# spec's machine swings up to 30 ft off the centreline in lockstep, and the bridge's HTTP loop
# on a loaded machine took it past the lost limit once (ten cases on two cores).
APDS_COMMAND = (f"bash -c 'source {ROOT}/scripts/env.sh && export PYTHONPATH={ROOT}:$PYTHONPATH"
                " && exec python -m apds_ros2.tools.cli bridge --controller tracker'")
APDS_NAME = "the project's APDS through the ros_shim bridge (./apds bridge --controller tracker)"
MAX_PROGRAM_BYTES = 20 * 1024 * 1024    # a submission folder larger than this is refused
STOP_WAIT_S = 20.0                       # wall s a case process has to clean up when stopped


@dataclass
class Submission:
    """A program to grade: the folder copied for it, the entry file, or a command."""

    name: str            # as it appears in reports (the path given, or the command)
    label: str           # a folder name for its outputs
    folder: Path | None = None
    entry: str = ''
    command: str = ''
    whole: bool = True   # copy the whole folder (a folder PROGRAM), or its .py files (a file)


def parser(prog: str) -> argparse.ArgumentParser:
    p = command_parser(
        prog, (
            "Grade course programs by the spec's five test cases (55 points): each case on a\n"
            'fresh simulator at 2x real time, its ros_shim endpoint at http://localhost:3000\n'
            "inside the program's own network namespace, the program unmodified, as an\n"
            'unprivileged user with CPU, memory, process and file limits. The cases run side\n'
            'by side. Needs root (namespaces, users).'),
        (
            'examples:\n'
            '  ./apds grade my_apds.py                  a program importing ros_shim.py beside it\n'
            '  ./apds grade my_project/ --entry apds.py a folder, and the file to run\n'
            '  ./apds grade submissions/*/ --out grades one summary table and summary.csv\n'
            '  ./apds grade --cases 1,2 --timeout 60 my_apds.py\n'
            '  ./apds grade --command "java -jar apds.jar"      a program in any language\n'
            "  ./apds grade --apds                      this project's APDS, as a reference\n"
            '\ncases: 1 a full lap (10), 2 one package (10), 3 one, back, another (5),\n'
            '       4 Table 1 in FCFS order (15), 5 Table 1 in EDF order (15)\n'
            'exit status: 0 every case run passed, 1 some failed, 2 a refused command line.\n'
            'docs/grading.md has every rule and the sandbox.'))
    p.add_argument('programs', nargs='*', metavar='PROGRAM',
                   help='a .py file (run with the .py files beside it) or a folder')
    p.add_argument('--command', default='',
                   help='grade a shell command instead (run in the same sandbox, from an empty '
                        'scratch folder)')
    p.add_argument('--apds', action='store_true',
                   help="grade this project's own APDS, through the ros_shim bridge, as a "
                        'course program (a reference: it passes all five)')
    p.add_argument('--entry', default='',
                   help="the file to run in a folder PROGRAM (default: the folder's only .py "
                        f'besides {SHIM_NAME}, or main.py)')
    p.add_argument('--cases', default='1,2,3,4,5', help='which cases (default 1,2,3,4,5)')
    p.add_argument('--out', default='',
                   help='output folder (default out/grade/<program>, or out/grade for several)')
    p.add_argument('--timeout', type=positive, default=0.0,
                   help="wall seconds each case may take at most (default: the case's own "
                        'limit at 2x plus a start-up grace)')
    p.add_argument('--no-plots', action='store_true', help='skip the path and e(t) pictures')
    p.add_argument('--record', action='store_true',
                   help="record each case's run as a rosbag2 bag in caseN/bag/ "
                        '(docs/recording.md)')
    return p


def _label(text: str) -> str:
    base = Path(text.rstrip('/')).name if text else 'program'
    return ''.join(ch if ch.isalnum() or ch in '-_.' else '_' for ch in base)[:60] or 'program'


def submissions(args: argparse.Namespace) -> list[Submission]:
    """The programs named, each checked now (a CommandLineError names what is wrong)."""
    if sum(map(bool, (args.command, args.programs, args.apds))) > 1:
        raise CommandLineError('give one of PROGRAMs, --command CMD or --apds')
    if args.apds:
        return [Submission(name=APDS_NAME, label='apds', command=APDS_COMMAND)]
    if args.command:
        return [Submission(name=args.command, label='command', command=args.command)]
    if not args.programs:
        raise CommandLineError('no PROGRAM given (a .py file or a folder; or --command CMD)')
    out, labels = [], set()
    for text in args.programs:
        sub = _submission(text, args.entry)
        while sub.label in labels:
            sub.label += '_'
        labels.add(sub.label)
        out.append(sub)
    return out


def _submission(text: str, entry: str) -> Submission:
    path = Path(text)
    if path.is_file():
        if path.suffix != '.py':
            raise CommandLineError(f'{text}: not a .py file (a program in another language: '
                                   '--command)')
        return Submission(name=text, label=_label(path.stem), folder=path.parent,
                          entry=path.name, whole=False)
    if not path.is_dir():
        raise CommandLineError(f'{text}: no such file or folder')
    if entry:
        if not (path / entry).is_file():
            raise CommandLineError(f'--entry: {text} has no file {entry}')
        return Submission(name=text, label=_label(text), folder=path, entry=entry)
    candidates = sorted(p.name for p in path.glob('*.py') if p.name != SHIM_NAME)
    if len(candidates) == 1:
        chosen = candidates[0]
    elif 'main.py' in candidates:
        chosen = 'main.py'
    else:
        raise CommandLineError(f'{text}: which file is the program? give --entry '
                               f'(found: {", ".join(candidates) or "no .py file"})')
    return Submission(name=text, label=_label(text), folder=path, entry=chosen)


def stage(sub: Submission, into: Path) -> Path | None:
    """Copy the program's files into ``into`` (a folder PROGRAM whole; a file PROGRAM with
    the .py files beside it): the cases copy from there, the original stays untouched."""
    if sub.folder is None:
        return None
    if into.exists():
        shutil.rmtree(into)
    if not sub.whole:
        into.mkdir(parents=True)
        for f in sorted(sub.folder.glob('*.py')):
            shutil.copy2(f, into / f.name)
    else:
        size = sum(f.stat().st_size for f in sub.folder.rglob('*') if f.is_file())
        if size > MAX_PROGRAM_BYTES:
            raise CommandLineError(f'{sub.name}: {size / 1e6:.0f} MB, more than a program '
                                   f'({MAX_PROGRAM_BYTES / 1e6:.0f} MB at most)')
        shutil.copytree(sub.folder, into, ignore=shutil.ignore_patterns(
            '__pycache__', '*.pyc', '.git'))
    return into


def grade_one(sub: Submission, out: Path, chosen: Sequence[gc.Case], timeout: float,
              plots: bool, hidden: Sequence[str] = (), say: Any = print,
              record: bool = False) -> dict[str, Any]:
    """Every chosen case of ``sub``, side by side; its grade (also written into ``out``)."""
    out.mkdir(parents=True, exist_ok=True)
    staged = stage(sub, out / 'program')
    procs: list[tuple[gc.Case, subprocess.Popen, Path]] = []
    specs = {c.number: _spec(c, sub, staged, out, timeout, plots, hidden, record)
             for c in chosen}
    longest = max(wall_limit(spec) for spec in specs.values())
    say(f'grading {sub.name}: cases {", ".join(str(c.number) for c in chosen)}, side by side '
        f'(at most {longest:.0f} s)')
    try:
        for case in chosen:
            folder = out / f'case{case.number}'
            folder.mkdir(parents=True, exist_ok=True)
            spec_file = folder / 'spec.json'
            spec_file.write_text(spec_json(specs[case.number]))
            log = open(folder / 'grader.log', 'wb')   # noqa: SIM115 - closed with the process
            procs.append((case, subprocess.Popen(
                [sys.executable, '-m', 'apds_ros2.grade.runner', str(spec_file)],
                stdout=log, stderr=subprocess.STDOUT, start_new_session=True), folder))
            log.close()
        records = []
        for case, proc, folder in procs:
            proc.wait()
            record = _collect(case, folder, proc.returncode)
            say(f'  case {case.number}: {"PASS" if record["passed"] else "FAIL"} '
                f'{record["points"]}/{case.points}  {record["reason"]}')
            records.append(record)
    finally:
        _stop_all([p for _, p, _ in procs])
    grade = grade_record(sub.name, records)
    write_grade(out, grade)
    return grade


def _spec(case: gc.Case, sub: Submission, staged: Path | None, out: Path, timeout: float,
          plots: bool, hidden: Sequence[str], record: bool = False) -> CaseSpec:
    return CaseSpec(case=case.number, out=str(out / f'case{case.number}'),
                    program_dir=str(staged) if staged else '', entry=sub.entry,
                    command=sub.command, timeout_s=timeout, plots=plots, hidden=list(hidden),
                    record=record)


def _collect(case: gc.Case, folder: Path, returncode: int | None) -> dict[str, Any]:
    """The case's verdict record, or one saying the grader itself failed (never a pass)."""
    try:
        record = json.loads((folder / 'verdict.json').read_text())
    except (OSError, ValueError):
        tail = ''
        try:
            lines = (folder / 'grader.log').read_text(errors='replace').strip().splitlines()
            tail = lines[-1] if lines else ''
        except OSError:
            pass
        record = {'case': case.number, 'title': case.title, 'max_points': case.points,
                  'passed': False, 'points': 0,
                  'reason': f'not graded: the grader failed (status {returncode}): '
                            f'{tail or "no output"} (see grader.log)', 'files': ['grader.log']}
    record['folder'] = folder.name
    return record


def _stop_all(procs: Sequence[subprocess.Popen]) -> None:
    """Ask every case process still running to stop (each cleans up its own), then make sure."""
    live = [p for p in procs if p.poll() is None]
    for p in live:
        p.terminate()
    end = time.monotonic() + STOP_WAIT_S
    for p in live:
        try:
            p.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    if live:
        from apds_ros2.grade.sandbox import sweep_stale
        sweep_stale()


def main(argv: Sequence[str] | None = None, prog: str = 'apds grade') -> int:
    args = parser(prog).parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        chosen = gc.parse_cases(args.cases)
    except ValueError as exc:
        raise CommandLineError(str(exc)) from exc
    subs = submissions(args)
    if os.geteuid() != 0:
        raise CommandLineError('needs root: it makes a network namespace per case and runs '
                               'the program as an unprivileged user')
    from apds_ros2.grade.sandbox import sweep_stale
    sweep_stale()
    several = len(subs) > 1
    base = Path(args.out or ('out/grade' if several else f'out/grade/{subs[0].label}'))
    grades = []
    # Emptied for every program: where the submissions lie and where the grades go (the
    # other students' programs and results); each case's scratch inside stays its own.
    hidden = sorted({str(s.folder.resolve()) for s in subs if s.folder is not None}
                    | {str(base.resolve())})
    try:
        for sub in subs:
            out = base / sub.label if several else base
            grade = grade_one(sub, out, chosen, args.timeout, not args.no_plots, hidden,
                              record=args.record)
            print(f'\n{sub.name}: {grade["points"]}/{grade["max_points"]} points\n')
            print(table(grade))
            print(f'\nreport: {out / "report.md"}  (grade.json, junit.xml, per case: '
                  'results, events, plots, the program\'s output)\n')
            grades.append(grade)
    except KeyboardInterrupt:
        print(f'{prog}: interrupted; every case stopped and cleaned up', file=sys.stderr)
        return 130
    if several:
        print(write_summary(base, grades))
        print(f'\nsummary: {base / "summary.csv"}')
    return 0 if all(r['passed'] for g in grades for r in g['cases']) else 1


if __name__ == '__main__':
    exit_guarded(main, 'python -m apds_ros2.tools.grade')
