#!/usr/bin/env python3
"""vsa_arm benchmarks: each figure beside a yardstick measured in the same run.

    python benchmarks/run.py --output bench.json              # every quick benchmark, 3 reps
    python benchmarks/run.py --full --reps 5 --fifo 10 --output bench.json
    python benchmarks/run.py --quick --output /tmp/b.json     # 3 s windows, 1 rep
    python benchmarks/run.py --only loop_default --only mirror_default --reps 5
    python benchmarks/run.py --list

Repetitions are interleaved (A B C A B C ...), each run a fresh process tree
(``run.py --one NAME``) on a ROS_DOMAIN_ID reserved for it (ament's
domain_coordinator: no other test or benchmark run on this machine has it),
with localhost discovery; ``--fifo PRIO`` runs each under SCHED_FIFO (chrt,
root), which keeps a shared machine's load off the figures. The summary
gives the median and range over the repetitions, every figure beside its
yardstick (a bare rclpy mirror of the same graph, four bare relays, a bare
node's start), the ratios, and the targets, judged as ratios wherever an
absolute figure would depend on the machine. One JSON holds everything:
meta (command, machine, load before and after), every run, the summary.
The exit status is 1 when a target is not met or a benchmark failed.

Benchmarks live in loops.py, latency.py, startup.py and simcost.py
(``register(name, fn, quick=...)``, harness.py); what each figure means:
docs/benchmarks.md.
"""

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import traceback

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(os.path.dirname(HERE), 'tools'))

from harness import BENCHMARKS, Context, busy_processes, fmt, machine_state, \
    session_members  # noqa: E402
import loops  # noqa: E402,F401 - registers its benchmarks (this order is the run's)
import startup  # noqa: E402,F401
import latency  # noqa: E402,F401
import simcost  # noqa: E402,F401

RUN_TIMEOUT = 300.0     # s for one benchmark run, start to stop


# --- hardware bridge: benchmarks/bench_bridge.py -----------------------------------

from harness import register  # noqa: E402
from bench_bridge import bridge_udp, echo_yardstick  # noqa: E402
register('bridge_udp_500hz', bridge_udp)
register('bridge_echo_yardstick', echo_yardstick)


# --- figures beside their yardsticks, and the targets --------------------------------

# (label, benchmark, key, yardstick benchmark, yardstick key): the ratio is figure / yardstick
PAIRS = [
    ('default launch, CPU per cycle', 'loop_default', 'cpu_per_cycle_us', 'mirror_default',
     'cpu_per_cycle_us'),
    ('default launch, on time', 'loop_default', 'on_time_fraction', 'mirror_default',
     'on_time_fraction'),
    ('default launch, CPU total', 'loop_default', 'cpu_total_core', 'chain_1000hz',
     'cpu_total_core'),
    ('default launch, CPU in callbacks per cycle (timed runs)', 'callbacks_default',
     'callbacks_us', 'callbacks_mirror_default', 'callbacks_us'),
    ('default launch, main threads outside callbacks per cycle (timed runs)',
     'callbacks_default', 'outside_us', 'callbacks_mirror_default', 'outside_us'),
    ('default launch on Fast DDS\'s own transports (VSA_ARM_TRANSPORT=shm), CPU per cycle',
     'loop_default_shm', 'cpu_per_cycle_us', 'mirror_default_shm', 'cpu_per_cycle_us'),
    ('default launch --realtime, on time', 'loop_default_realtime', 'on_time_fraction',
     'mirror_default_realtime', 'on_time_fraction'),
    ('default launch --realtime, CPU per cycle', 'loop_default_realtime', 'cpu_per_cycle_us',
     'mirror_default_realtime', 'cpu_per_cycle_us'),
    ('one process, CPU per cycle', 'loop_single', 'cpu_per_cycle_us', 'mirror_single',
     'cpu_per_cycle_us'),
    ('one process, on time', 'loop_single', 'on_time_fraction', 'mirror_single',
     'on_time_fraction'),
    ('process per node, CPU per cycle', 'loop_per_node', 'cpu_per_cycle_us', 'mirror_per_node',
     'cpu_per_cycle_us'),
    ('default launch at 1 kHz, CPU per cycle', 'loop_default_1000hz', 'cpu_per_cycle_us',
     'mirror_default_1000hz', 'cpu_per_cycle_us'),
    ('lockstep one process, real-time factor', 'lockstep_single', 'real_time_factor',
     'mirror_lockstep_single', 'real_time_factor'),
    ('lockstep one process at 1 kHz, real-time factor', 'lockstep_single_1000hz',
     'real_time_factor', 'mirror_lockstep_single_1000hz', 'real_time_factor'),
    ('lockstep one process at 1 kHz, CPU per step', 'lockstep_single_1000hz',
     'cpu_per_step_us', 'mirror_lockstep_single_1000hz', 'cpu_per_step_us'),
    ('lockstep, real-time factor vs the pure loop', 'lockstep_single', 'real_time_factor',
     'pure_loop', 'real_time_factor'),
    ('plant process start', 'startup', 'plant_s', 'startup', 'bare_s'),
    ('control process start', 'startup', 'control_s', 'startup', 'bare_s'),
    ('vsa_arm_launch to holding', 'startup', 'launch_holding_s', 'startup', 'bare_s'),
    ('motor_pid latency p50', 'latency_pid', 'node_p50_us', 'latency_pid', 'relay_p50_us'),
    ('decoupler latency p50', 'latency_decoupler', 'node_p50_us', 'latency_decoupler',
     'relay_p50_us'),
    ('bridge, cycles with every reply', 'bridge_udp_500hz', 'complete_fraction',
     'bridge_echo_yardstick', 'complete_fraction'),
    ('bridge, SYNC -> all replies p99', 'bridge_udp_500hz', 'sync_to_replies_p99_us',
     'bridge_echo_yardstick', 'sync_to_replies_p99_us'),
    ('bridge, CPU per cycle (vs a bare python-can master)', 'bridge_udp_500hz',
     'cpu_bridge_us_per_cycle', 'bridge_echo_yardstick', 'cpu_master_us_per_cycle'),
]

# (target, benchmark, key, how, test): how is 'ratio' (to the PAIRS yardstick), 'value'
# (the median over the repetitions) or 'worst' (the largest: a thing that must never happen)
TARGETS = [
    ('default launch: >= 99 % of cycles on time', 'loop_default', 'on_time_fraction', 'value',
     lambda v: v >= 0.99),
    ('default launch --realtime (SCHED_FIFO): >= 99 % of cycles on time',
     'loop_default_realtime', 'on_time_fraction', 'value', lambda v: v >= 0.99),
    ('default launch: CPU <= 2 x four bare relays at 1 kHz (<= 1 core where they cost 0.5)',
     'loop_default', 'cpu_total_core', 'ratio', lambda r: r <= 2.0),
    ('default launch: CPU per cycle <= 1.2 x its bare mirror', 'loop_default',
     'cpu_per_cycle_us', 'ratio', lambda r: r <= 1.2),
    ('one process: CPU per cycle <= 1.2 x its bare mirror', 'loop_single',
     'cpu_per_cycle_us', 'ratio', lambda r: r <= 1.2),
    ('lockstep, one process: >= 3 x real time with the loop at 1 kHz',
     'lockstep_single_1000hz', 'real_time_factor', 'value', lambda v: v >= 3.0),
    ('lockstep, one process: >= 3 x real time at the default loop rate (500 Hz)',
     'lockstep_single', 'real_time_factor', 'value', lambda v: v >= 3.0),
    ('lockstep, one process: deterministic (two runs identical to the bit)',
     'lockstep_deterministic', 'deterministic', 'value', lambda v: v is True),
    ('lockstep, one process: deterministic across the repetitions', 'lockstep_single',
     'deterministic', 'value', lambda v: v is True),
    ('each process ready <= 1 s after it starts (plant)', 'startup', 'plant_s', 'value',
     lambda v: v <= 1.0),
    ('each process ready <= 1 s after it starts (control)', 'startup', 'control_s', 'value',
     lambda v: v <= 1.0),
    ('vsa_arm_launch holding position <= 3 s after it starts', 'startup', 'launch_holding_s',
     'value', lambda v: v <= 3.0),
    ('a CLI starting does not make the arm go limp (no zero-torque step in any repetition)',
     'starvation_cli', 'zero_torque_steps', 'worst', lambda v: v == 0),
    ('motor_pid adds <= 30 % to a relay hop (p50)', 'latency_pid', 'node_p50_us', 'ratio',
     lambda r: r <= 1.3),
    ('decoupler adds <= 30 % to a relay hop (p50)', 'latency_decoupler', 'node_p50_us', 'ratio',
     lambda r: r <= 1.3),
    ('bridge, 4 drives at 500 Hz over udp: >= 99.5 % of cycles with every reply',
     'bridge_udp_500hz', 'complete_fraction', 'value', lambda v: v >= 0.995),
    ('bridge: SYNC -> all replies p99 < 1 ms', 'bridge_udp_500hz', 'sync_to_replies_p99_us',
     'value', lambda v: v < 1000.0),
    ('bridge: CPU < 0.3 core', 'bridge_udp_500hz', 'cpu_bridge_core', 'value',
     lambda v: v < 0.3),
    ('bridge: bus silence -> quick stop within 20 ms (bus time)', 'bridge_udp_500hz',
     'bridge_reaction_ms', 'value', lambda v: v <= 20.0),
    ('drives: bridge silent -> quick stop (EMCY) within 20 ms (bus time)', 'bridge_udp_500hz',
     'drive_reaction_ms', 'value', lambda v: v <= 20.0),
]


def flatten(figures):
    """The numeric figures of one run, nested dicts joined with '_' (node.p50_us ->
    node_p50_us), tables and per-process data left out."""
    out = {}
    for key, value in figures.items():
        if key in ('table', 'processes', 'fingerprint', 'env', 'timing'):
            continue
        if isinstance(value, dict):
            out.update({f'{key}_{k}': v for k, v in flatten(value).items()})
        elif isinstance(value, (int, float)):
            out[key] = value
    return out


def figure_summary(values):
    """Median, min, max and count of one figure over the repetitions (a flag: all of
    them must hold)."""
    if all(isinstance(v, bool) for v in values):
        return {'median': all(values), 'min': min(values), 'max': max(values),
                'n': len(values)}
    return {'median': statistics.median(values), 'min': min(values), 'max': max(values),
            'n': len(values)}


def summarise(runs):
    """{benchmark: {key: {'median', 'min', 'max', 'n'}}} over the good runs; lockstep
    fingerprints compared across repetitions (``deterministic``)."""
    out = {}
    for name, reps in runs.items():
        good = [flatten(r) for r in reps if 'error' not in r]
        keys = sorted({k for r in good for k in r})
        out[name] = {k: figure_summary(vals)
                     for k in keys for vals in [[r[k] for r in good if k in r]] if vals}
        loads = [r['load_before_after'][1][0] for r in reps if r.get('load_before_after')]
        if loads:
            out[name]['load_1min'] = figure_summary(loads)
        prints = [r['fingerprint'] for r in reps if r.get('fingerprint')]
        if len(prints) >= 2:
            common = set.intersection(*(set(p) for p in prints))
            same = bool(common) and all(p[s] == prints[0][s] for p in prints for s in common)
            out[name]['deterministic'] = {'median': same, 'compared_states': len(common),
                                          'n': len(prints)}
    return out


def median(summary, name, key):
    entry = summary.get(name, {}).get(key)
    return None if entry is None else entry['median']


def paired_ratios(runs, name, key, yard, yard_key):
    """figure / yardstick of each repetition that has both (interleaved runs: the
    yardstick ran right beside the figure, under the same load)."""
    out = []
    for a, b in zip(runs.get(name, []), runs.get(yard, [])):
        v, y = flatten(a).get(key), flatten(b).get(yard_key)
        if 'error' not in a and 'error' not in b and v is not None and y:
            out.append(v / y)
    return out


def pairs(summary, runs):
    """Each figure beside its yardstick; the ratio is the median of the per-repetition
    ratios (the ratio of the medians, where they differ in count, when there are none)."""
    rows = []
    for label, name, key, yard, yard_key in PAIRS:
        v, y = median(summary, name, key), median(summary, yard, yard_key)
        if v is None and y is None:
            continue
        per_rep = paired_ratios(runs, name, key, yard, yard_key)
        of_medians = v / y if v is not None and y not in (None, 0) else None
        rows.append({'label': label, 'benchmark': name, 'key': key, 'value': v,
                     'range': summary.get(name, {}).get(key), 'yardstick': f'{yard}.{yard_key}',
                     'yardstick_value': y, 'load_1min': median(summary, name, 'load_1min'),
                     'ratios_per_rep': per_rep, 'ratio_of_medians': of_medians,
                     'ratio': statistics.median(per_rep) if per_rep else of_medians})
    return rows


def judge(summary, pair_rows):
    ratios = {(r['benchmark'], r['key']): r['ratio'] for r in pair_rows}
    out = []
    for text, name, key, kind, test in TARGETS:
        entry = summary.get(name, {}).get(key)
        value = ratios.get((name, key)) if kind == 'ratio' else \
            None if entry is None else entry['max'] if kind == 'worst' else entry['median']
        out.append({'target': text, 'benchmark': name, 'key': key, 'kind': kind,
                    'value': value, 'met': None if value is None else bool(test(value))})
    return out


# --- running ----------------------------------------------------------------------------

def run_one(name, duration, quick, executor):
    """One benchmark in this process; its figures as a dict."""
    fn, kwargs, _quick = BENCHMARKS[name]
    ctx = Context(duration=duration, quick=quick, executor=executor,
                  log_dir=tempfile.mkdtemp(prefix=f'vsa_arm_bench_{name}_'))
    try:
        figures = fn(ctx, **kwargs)
    except Exception as exc:  # noqa: BLE001 - report it as the run's result
        traceback.print_exc()
        figures = {'error': f'{type(exc).__name__}: {exc}'}
    finally:
        ctx.cleanup()
    figures['logs'] = ctx.log_dir
    return figures


def run_subprocess(name, args):
    """``run.py --one NAME`` in its own session on a reserved domain (under chrt -f with
    --fifo); its figures, or {'error': ...}."""
    from vsa_arm_bringup.testing import reserved_domain
    fifo = ['chrt', '-f', str(args.fifo)] if args.fifo else []
    with reserved_domain() as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   VSA_ARM_EXECUTOR=args.executor)
        argv = fifo + [sys.executable, __file__, '--one', name, '--duration', str(args.duration),
                       '--executor', args.executor] + (['--quick'] if args.quick else [])
        proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, start_new_session=True)
        try:
            out, err = proc.communicate(timeout=RUN_TIMEOUT)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, 9)
            proc.communicate()
            return {'error': f'timeout after {RUN_TIMEOUT} s', 'domain': domain}
        # Whatever of the run's session outlived it (a node process hung in its teardown,
        # orphaned) would load the machine through every later run: named, then killed.
        leftover = session_members(proc.pid)
        for pid in leftover:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, 9)
    try:
        figures = json.loads(out.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {'error': (err or out)[-2000:], 'domain': domain}
    figures['domain'] = domain
    if leftover:
        figures['leftover_processes'] = sorted(leftover.values())
    return figures


def print_run(name, rep, figures):
    before, after = figures.get('load_before_after', (None, None))
    print(f'\n== {name} (rep {rep + 1}; load {before} -> {after})', flush=True)
    for label, value in figures.get('table', [('error', figures.get('error'))]):
        print(f'   {label:34s} {value}', flush=True)
    for command in figures.get('leftover_processes', ()):
        print(f'   WARNING: outlived the run, killed: {command}', flush=True)


def print_summary(pair_rows, targets):
    print('\n== figures beside their yardsticks (median over the repetitions)')
    for r in pair_rows:
        span = r['range']
        extent = '' if not span or span['n'] < 2 else \
            f' ({fmt(span["min"], 3)}..{fmt(span["max"], 3)}, n={span["n"]})'
        reps = '' if len(r['ratios_per_rep']) < 2 else \
            f' [{", ".join(fmt(x, 2) for x in r["ratios_per_rep"])}]'
        print(f'   {r["label"]:44s} {fmt(r["value"], 3)}{extent}  |  {r["yardstick"]} '
              f'{fmt(r["yardstick_value"], 3)}  ->  ratio {fmt(r["ratio"], 2)}{reps}'
              f'  (load {fmt(r["load_1min"], 1)})')
    print('\n== targets')
    for t in targets:
        mark = {True: 'met    ', False: 'NOT MET', None: 'not run'}[t['met']]
        value = '' if t['value'] is None else f' ({t["kind"]} {t["value"]:.3g})' \
            if not isinstance(t['value'], bool) else f' ({t["value"]})'
        print(f'   [{mark}] {t["target"]}{value}')


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog=__doc__.split('\n\n', 1)[1])
    parser.add_argument('--output', help='JSON file to write')
    parser.add_argument('--quick', action='store_true', help='3 s windows, 1 repetition')
    parser.add_argument('--full', action='store_true',
                        help='also the full-only benchmarks (layouts, 1 kHz, transports)')
    parser.add_argument('--reps', type=int, help='interleaved repetitions (default 3, quick 1)')
    parser.add_argument('--only', action='append', metavar='NAME',
                        help='run only this benchmark (repeatable)')
    parser.add_argument('--list', action='store_true', help='list the benchmarks and exit')
    parser.add_argument('--duration', type=float,
                        help='seconds of measurement per ROS benchmark (default 10, quick 3)')
    parser.add_argument('--executor', choices=('events', 'single'), default='events')
    parser.add_argument('--fifo', type=int, metavar='PRIO',
                        help='run each benchmark under SCHED_FIFO at PRIO (chrt -f; root)')
    parser.add_argument('--one', metavar='NAME', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.duration = args.duration or (3.0 if args.quick else 10.0)
    args.reps = args.reps or (1 if args.quick else 3)
    return args


def main(argv=None):
    args = parse_args(argv)
    if args.list:
        for name, (fn, kwargs, quick) in BENCHMARKS.items():
            extra = ', '.join(f'{k}={v}' for k, v in kwargs.items())
            doc = ' '.join((fn.__doc__ or '').strip().split('\n\n')[0].split())
            extra = f' [{extra}]' if extra else ''
            print(f'{name:26s} {"" if quick else "(--full) "}{doc}{extra}')
        return 0
    if args.one:
        print(json.dumps(run_one(args.one, args.duration, args.quick, args.executor),
                         default=str))
        return 0
    names = args.only or [n for n, (_f, _k, quick) in BENCHMARKS.items() if quick or args.full]
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        print(f'unknown benchmark(s) {unknown}; --list shows them', file=sys.stderr)
        return 2
    meta = {'command': ' '.join([os.path.relpath(sys.argv[0])] + sys.argv[1:]),
            'date': time.strftime('%Y-%m-%d %H:%M:%S %z'), 'reps': args.reps,
            'duration_s': args.duration, 'quick': args.quick, 'executor': args.executor,
            'fifo_priority': args.fifo, 'before': machine_state(),
            'busy_before': busy_processes()}
    print(f'vsa_arm benchmarks: {len(names)} x {args.reps} runs, {args.duration:g} s windows, '
          f'load {meta["before"]["loadavg_1_5_15"]}'
          f'{f", SCHED_FIFO {args.fifo}" if args.fifo else ""}', flush=True)
    for pid, (core, command) in meta['busy_before'].items():
        print(f'   WARNING: busy before the run: pid {pid} at {core} core: {command}')
    runs = {name: [] for name in names}
    started = time.monotonic()
    for rep in range(args.reps):
        for name in names:
            t0, load = time.monotonic(), machine_state()['loadavg_1_5_15']
            figures = run_subprocess(name, args)
            figures['wall_s'] = round(time.monotonic() - t0, 1)
            figures['load_before_after'] = [load, machine_state()['loadavg_1_5_15']]
            runs[name].append(figures)
            print_run(name, rep, figures)
    meta['after'] = machine_state()
    meta['total_wall_s'] = round(time.monotonic() - started, 1)
    summary = summarise(runs)
    pair_rows = pairs(summary, runs)
    targets = judge(summary, pair_rows)
    print_summary(pair_rows, targets)
    print(f'\nload before {meta["before"]["loadavg_1_5_15"]}, after '
          f'{meta["after"]["loadavg_1_5_15"]}; {meta["total_wall_s"]} s')
    if args.output:
        with open(args.output, 'w') as f:
            json.dump({'meta': meta, 'runs': runs, 'summary': summary, 'pairs': pair_rows,
                       'targets': targets}, f, indent=1, default=str)
        print(f'wrote {args.output}')
    failed = [t['target'] for t in targets if t['met'] is False]
    errors = [name for name, reps in runs.items() if any('error' in r for r in reps)]
    if errors:
        print(f'benchmark(s) with errors: {", ".join(errors)}')
    if failed:
        print(f'{len(failed)} target(s) NOT MET')
    return 1 if failed or errors else 0


if __name__ == '__main__':
    sys.exit(main())
