"""Run a scenario (all its runs) headless or through the suite, and write its files.

    results = run_scenario(get('impact_load'), mode='headless')
    write_outputs(module, results, 'out/')   # out/impact_load.{png,csv,json}

The JSON holds ``runs``: one object per run with its inputs and metrics
(SI, rad; a metric that never happened, e.g. an infinite settling time, is
null). The CSV holds every run's trace at the scenario's CSV_RATE, one row
per sample, the run's index and label first. The PNG is the paper's figure
layout (vsa_arm_bringup.scenarios.figures).
"""

from dataclasses import dataclass
import csv
import json
import math
import os
from pathlib import Path
import sys

import numpy as np

from vsa_arm_control.config import NAMESPACE

from .definition import STEP, Run, Trace
from .headless import HeadlessBag, run_headless

MODES = ('headless', 'ros')
CSV_COLUMNS = ('run', 'label', 't', 'q_shoulder', 'q_elbow', 'q_d_shoulder', 'q_d_elbow',
               'q_ref_shoulder', 'q_ref_elbow', 'K_d_shoulder', 'K_d_elbow',
               'K_used_shoulder', 'K_used_elbow', 'K_shoulder', 'K_elbow',
               'F_shoulder_m1', 'F_shoulder_m2', 'F_elbow_m1', 'F_elbow_m2',
               'contact_force', 'in_contact', 'dq_shoulder', 'dq_elbow')


@dataclass
class Result:
    """One run, its trace and its metrics."""

    run: Run
    trace: Trace
    metrics: dict


class Progress:
    """A tqdm bar over simulated seconds, shown once a scenario takes > 2 s (on a TTY)."""

    def __init__(self, total, desc, enabled=True):
        self.bar = None
        if not enabled:
            return
        try:
            from tqdm import tqdm
        except ImportError:                  # a plain line instead
            self.bar = _Line(total, desc)
            return
        self.bar = tqdm(total=round(total, 3), desc=desc, unit='s', delay=2.0,
                        bar_format='{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} '
                                   's simulated [{elapsed}<{remaining}]',
                        file=sys.stderr, disable=None)

    def __call__(self, seconds):
        if self.bar is not None:
            self.bar.update(seconds)

    def close(self):
        if self.bar is not None:
            self.bar.close()


class _Line:
    """Progress without tqdm: one line per 10 %."""

    def __init__(self, total, desc):
        self.total, self.desc, self.done, self.shown = total, desc, 0.0, 0

    def update(self, seconds):
        self.done += seconds
        tenth = int(10 * self.done / self.total) if self.total else 10
        if tenth > self.shown and sys.stderr.isatty():
            self.shown = tenth
            print(f'{self.desc}: {10 * tenth}%', file=sys.stderr, flush=True)

    def close(self):
        pass


def run_scenario(module, mode='headless', quick=False, record=None, progress=True,
                 runs=None, namespace=NAMESPACE, **ros_options):
    """Every run of ``module`` (or ``runs``), in order; a list of Result.

    record: a directory; each run's topics (names in ``namespace``) go to the
    rosbag2 directory ``record/<scenario>_<nn>``. ros_options (domain_id,
    params_file, timeout) go to scenarios.ros.run_ros.
    """
    if mode not in MODES:
        raise ValueError(f'mode must be one of {MODES}, got {mode!r}')
    runs = list(runs if runs is not None else module.runs(quick=quick))
    bar = Progress(sum(r.total_time for r in runs), module.NAME, progress)
    results = []
    try:
        for i, run in enumerate(runs):
            bag_path = bag_directory(record, module.NAME, i) if record else None
            if mode == 'headless':
                bag = HeadlessBag(bag_path, namespace) if bag_path else None
                try:
                    trace = run_headless(run, bar, bag)
                finally:
                    if bag is not None:
                        bag.close()
            else:
                from .ros import run_ros
                trace = run_ros(run, bar, bag_path, namespace=namespace, **ros_options)
            results.append(Result(run, trace, module.metrics(run, trace)))
    finally:
        bar.close()
    return results


def bag_directory(record, name, index):
    """Where run ``index`` of scenario ``name`` is recorded under ``record``."""
    return os.path.join(record, f'{name}_{index + 1:02d}')


# --- files ---------------------------------------------------------------------------

def _plain(value):
    """JSON-safe: numpy scalars to floats, non-finite floats to None, tuples to lists."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def result_document(module, results, mode, quick=False):
    """The JSON document of a scenario's results."""
    doc = {
        'scenario': module.NAME,
        'figure': module.FIGURE,
        'title': module.TITLE,
        'mode': mode,
        'quick': bool(quick),
        'units': 'SI: rad, rad/s, s, N, N m, N m/rad, kg',
        'paper': list(module.PAPER),
        'runs': module.json_runs(results) if hasattr(module, 'json_runs') else
        [{'label': r.run.label, **r.run.inputs, **r.metrics} for r in results],
    }
    if hasattr(module, 'summary'):
        doc['summary'] = module.summary(results)
    return _plain(doc)


def csv_rows(module, results):
    """The CSV's rows (lists of values, CSV_COLUMNS order)."""
    rate = getattr(module, 'CSV_RATE', 100.0)
    rows = []
    for i, r in enumerate(results):
        tr = r.trace
        every = max(int(round(1.0 / (rate * STEP))), 1)
        idx = np.arange(0, len(tr.t), every)
        q_d = r.run.setpoints(tr.t[idx])
        k_d = r.run.stiffness_requested(tr.t[idx])
        cols = np.column_stack([tr.t[idx], tr.q[idx], q_d, tr.q_ref[idx], k_d,
                                tr.stiffness_used[idx], tr.stiffness[idx], tr.tension[idx],
                                tr.contact_force[idx], tr.in_contact[idx], tr.dq[idx]])
        rows.extend([i + 1, r.run.label, *(f'{v:.6g}' for v in row)] for row in cols)
    return rows


def write_outputs(module, results, output_dir, mode='headless', quick=False, plot=True):
    """DIR/NAME.json, DIR/NAME.csv and (plot) DIR/NAME.png; returns their paths."""
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    paths['json'] = out / f'{module.NAME}.json'
    paths['json'].write_text(json.dumps(result_document(module, results, mode, quick),
                                        indent=1) + '\n')
    paths['csv'] = out / f'{module.NAME}.csv'
    with open(paths['csv'], 'w', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(CSV_COLUMNS)
        writer.writerows(csv_rows(module, results))
    if plot:
        from .figures import save_figure
        paths['png'] = out / f'{module.NAME}.png'
        save_figure(module, results, paths['png'], mode)
    return paths
