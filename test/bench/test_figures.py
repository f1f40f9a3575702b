"""README's and docs/performance.md's figure tables are what apds_ros2/tools/figures.py makes
of the committed results in bench/results/ (a figure edited by hand fails here), every figure
row names the command that measures it, and a marker naming a missing result file fails."""

from __future__ import annotations

import copy
import re

import pytest

from apds_ros2.tools import figures
from apds_ros2.tools.bench import RESULTS_DIR, ROOT

pytestmark = pytest.mark.unit


@pytest.fixture(scope='module')
def results() -> dict:
    return figures.load_results(ROOT / RESULTS_DIR)


@pytest.mark.parametrize('doc', figures.DOCUMENTS)
def test_documents_are_generated_from_the_results(doc: str, results: dict) -> None:
    text = (ROOT / doc).read_text()
    assert figures.BLOCK.search(text), f'{doc} has no generated block'
    assert figures.regenerate(text, results) == text, (
        f'{doc} differs from {RESULTS_DIR}/: ./apds bench --readme')


def figure_rows(text: str) -> list[str]:
    """The rows of every generated figure table (not the benchmarks' own tables)."""
    rows, inside = [], False
    for m in figures.BLOCK.finditer(text):
        for line in m.group('body').splitlines():
            if line.startswith('| figure | measured |'):
                inside = True
            elif not line.startswith('|'):
                inside = False
            elif inside and not line.startswith('|---'):
                rows.append(line)
    return rows


@pytest.mark.parametrize('doc', figures.DOCUMENTS)
def test_every_figure_row_names_its_command(doc: str) -> None:
    text = (ROOT / doc).read_text()
    rows = figure_rows(text)
    assert rows or 'figures:details' in text      # a document may show only a bench's tables
    for row in rows:
        assert re.search(r'\| `[^`]+` \|$', row), row


def test_a_value_edited_by_hand_is_found(results: dict) -> None:
    text = (ROOT / 'README.md').read_text()
    changed = copy.deepcopy(results)
    f = next(f for r in changed.values() for f in r['figures'] if f.get('readme'))
    f['value'] = -12345.0
    assert figures.regenerate(text, changed) != text


def test_table1_comes_from_its_result(results: dict) -> None:
    text = (ROOT / 'README.md').read_text()
    changed = copy.deepcopy(results)
    changed['table1']['results']['FCFS']['makespan'] = 1.0
    assert '| FCFS | ' in text and figures.regenerate(text, changed) != text


def test_a_missing_result_file_fails(results: dict) -> None:
    rest = {k: v for k, v in results.items() if k not in ('table1', 'soak_ros')}
    with pytest.raises(figures.FiguresError, match=r'table1\.json is missing'):
        figures.regenerate('<!-- figures:table1 -->\nold\n<!-- /figures -->\n', rest)
    with pytest.raises(figures.FiguresError, match=r'soak_ros\.json is missing'):
        figures.regenerate('<!-- figures:reliability soak_ros -->\n<!-- /figures -->\n', rest)


def test_named_files_give_all_their_figures_when_none_is_marked(results: dict) -> None:
    name, result = next(iter(results.items()))
    plain = {name: {**result, 'figures': [{k: v for k, v in f.items() if k != 'readme'}
                                          for f in result['figures']]}}
    out = figures.regenerate(f'<!-- figures:reliability {name} -->\n<!-- /figures -->\n', plain)
    assert out.count('\n| ') == len(result['figures']) + 1       # the header and every figure
