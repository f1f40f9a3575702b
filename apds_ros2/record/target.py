"""Where a bag may be written: the one check every ``--record`` option and the recorder node
make before anything starts (light: no ROS, no rosbags)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def bag_problem(path: str | Path) -> str | None:
    """Why a bag cannot be written to ``path`` (a folder to create), or None: refused, as
    ``ros2 bag record -o`` refuses, when it exists; and when its nearest existing parent is not
    a folder this process may write in."""
    if not str(path):
        return 'no bag folder named'
    target = Path(path)
    if target.exists() or target.is_symlink():
        return f'{target} exists already (a bag is written into a new folder)'
    parent = target.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        return f'{parent} is not a folder'
    if not os.access(parent, os.W_OK | os.X_OK):
        return f'{parent} is not writable'
    return None


def bag_argument(text: str) -> str:
    """argparse type of ``--record DIR``: the folder, refused with the problem."""
    problem = bag_problem(text)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return text


def add_record(parser: argparse.ArgumentParser, what: str = 'the run') -> None:
    """``--record DIR`` on a command."""
    parser.add_argument('--record', type=bag_argument, default=None, metavar='DIR',
                        help=f'record {what} as a rosbag2 bag (MCAP) into the new folder DIR '
                             '(docs/recording.md)')
