"""The FCFS vs EDF vs optimum experiment rendered: summary.md, experiment.png and
experiment.json, from the records and summary ``apds_ros2.analysis.experiment`` computed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from apds_ros2.analysis.experiment import METRICS, POLICIES, TABLE_OPT
from apds_ros2.analysis.optimal import OPTIMAL
from apds_ros2.ecs.world import rounded


def summary_markdown(doc: dict[str, Any], summary: dict[str, Any], command: str) -> str:
    """summary.md: the settings, each policy's statistics, the gaps to the optimum, FCFS
    against EDF and the model check, as ``analysis.experiment.summarize`` found them."""
    s, st = summary, doc['settings']
    n = s['workloads']
    lines = [
        '# FCFS vs EDF vs the optimum', '',
        f'Produced by `{command}`.', '',
        f"{n} workloads of {st['packages']} packages (seed {st['seed']}: workload i has seed "
        f"{st['seed']}*10000+i); arrivals uniform in [0, {st['window']}] s, houses uniform, "
        f"delivery times 1..6 s, deadline = arrival + uniform [{st['slack_min']}, "
        f"{st['slack_max']}] s. FCFS and EDF simulated (run_offline); OPTIMAL = branch and "
        f"bound on the {st['model']} model, replayed in the composition (its simulated "
        'numbers are used). Times in s.', '',
        f"**FCFS and EDF chose different orders on {s['differ']} of {n} workloads.**", '',
        '| policy | metric | mean | median | p90 | max |', '|---|---|---|---|---|---|']
    for name, by_metric in s['stats'].items():
        for m, d in by_metric.items():
            lines.append(f"| {name} | {m} | {d['mean']:.1f} | {d['median']:.1f} | "
                         f"{d['p90']:.1f} | {d['max']:.1f} |")
    lines += ['', '| policy | optimal (max lateness, then makespan) | optimal max lateness | '
                  'mean gap max lateness | max gap max lateness | mean gap makespan | '
                  'max gap makespan |', '|---|---|---|---|---|---|---|']
    for name, o in s['optimal'].items():
        g = s['gaps'][name]
        lines.append(f"| {name} | {o['lexicographic']}/{n} | {o['max_lateness']}/{n} | "
                     f"{g['max_lateness']['mean']:+.1f} | {g['max_lateness']['max']:+.1f} | "
                     f"{g['makespan']['mean']:+.1f} | {g['makespan']['max']:+.1f} |")
    lines += ['', 'Gap = policy minus OPTIMAL (simulated). On the workloads where FCFS and EDF '
                  f"differ ({s['differ']}):", '']
    for m, h in s['fcfs_vs_edf'].items():
        lines.append(f"- {m}: EDF better on {h['EDF_better']}, FCFS better on "
                     f"{h['FCFS_better']}, equal on {h['equal']}")
    lines += ['', 'Model check: the largest |predicted - simulated| drop-off over every '
                  f"package of FCFS, EDF and OPTIMAL in every workload: "
                  f"{s['max_abs_residual']:.1f} s; the model's own FCFS and EDF dispatch "
                  f"reproduced the simulated order on {s['model_dispatch_matches']['FCFS']}/{n} "
                  f"and {s['model_dispatch_matches']['EDF']}/{n} workloads.",
              f"Branch and bound: {s['search_nodes']['mean']:.0f} partial sequences expanded "
              f"on average, {s['search_nodes']['max']:.0f} at most.", '']
    if TABLE_OPT in s['optimal']:
        lines += [f'{TABLE_OPT}: the order the table model thinks optimal, scored exactly '
                  '(pose model), to show what the simpler model would have chosen.', '']
    return '\n'.join(lines)


def plot(doc: dict[str, Any], path: Path) -> None:
    """experiment.png: each metric's spread per policy, and the CDF of each policy's gap."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    recs = doc['workloads']
    names = [n for n in (*POLICIES, TABLE_OPT) if n in recs[0]['policies']]
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    for ax, m in zip(axes[0], METRICS, strict=True):
        ax.boxplot([[r['policies'][n][m] for r in recs] for n in names], showmeans=True)
        ax.set_xticks(range(1, len(names) + 1), names)
        ax.set_title(f'{m.replace("_", " ")} (s), {len(recs)} workloads (triangle: mean)')
        ax.grid(axis='y', alpha=0.3)
    for ax, m in zip(axes[1], METRICS, strict=True):
        for n in names:
            if n == OPTIMAL:
                continue
            gaps = sorted(r['gap'][n][m] for r in recs)
            ax.step(gaps, np.arange(1, len(gaps) + 1) / len(gaps), where='post', label=n)
        ax.set_xlabel(f'{m.replace("_", " ")}: policy - OPTIMAL (s)')
        ax.set_ylabel('fraction of workloads')
        ax.set_title(f'CDF of the gap in {m.replace("_", " ")}')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(out: Path, doc: dict[str, Any], summary: dict[str, Any], command: str,
          plots: bool = True) -> None:
    """experiment.json (the records and their summary), summary.md and, with ``plots``,
    experiment.png in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / 'experiment.json').write_text(json.dumps(
        rounded({**doc, 'summary': summary}), indent=1, sort_keys=True) + '\n')
    (out / 'summary.md').write_text(summary_markdown(doc, summary, command))
    if plots:
        plot(doc, out / 'experiment.png')
