"""rerun the paper's experiments (figs. 6-14): a figure, a CSV and a JSON per scenario"""

import signal
import sys

from ..scenarios import get, names
from .base import UsageError

EXAMPLES = ['vsa_arm scenario --list',
            'vsa_arm scenario impact_load --output-dir results',
            'vsa_arm scenario all --output-dir results',
            'vsa_arm scenario collision --ros --output-dir results_ros',
            'vsa_arm scenario impact_load --quick --record bags']
TIMEOUT = 60.0     # s: --ros, the suite's start-up


def add_arguments(p):
    p.add_argument('names', nargs='*', metavar='NAME',
                   help=f'scenario(s), or "all": {", ".join(names())}')
    p.add_argument('--list', action='store_true', help='name the scenarios and exit')
    p.add_argument('--output-dir', '-o', default='.', metavar='DIR',
                   help='where NAME.png, NAME.csv and NAME.json go (default: %(default)s)')
    p.add_argument('--ros', action='store_true',
                   help='run through the node suite (started in this process per run, '
                        'joint_sim in lockstep, simulated time) instead of the pure loop')
    p.add_argument('--quick', action='store_true',
                   help='a shortened variant (fewer, shorter runs: what the tests run)')
    p.add_argument('--record', metavar='DIR',
                   help='write each run\'s topics to the rosbag2 directory DIR/NAME_NN')
    p.add_argument('--no-plot', action='store_true', help='no PNG (JSON and CSV only)')
    p.add_argument('--domain-id', type=int, help='--ros: ROS_DOMAIN_ID of the suites '
                   '(default: a free one reserved for the run, else $ROS_DOMAIN_ID)')
    p.add_argument('--params-file', help='--ros: the suite\'s params file (default: the '
                   'installed config/vsa_arm.yaml)')


class Terminated(BaseException):
    """SIGTERM: leave the run so that recordings are closed (finally blocks). Not an
    Exception, like KeyboardInterrupt: no ``except Exception`` on its way (a malformed-
    message check around a deserialization) may take it for an error and go on."""


_TERMINATED = []


def _on_sigterm(_signum, _frame):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)     # one stop; closing is not interrupted
    _TERMINATED.append(True)
    raise Terminated()


def headlines(module, document):
    """One line per JSON run object: its label and the module's HEADLINE metrics."""
    lines = []
    for entry in document['runs']:
        cells = []
        for k in getattr(module, 'HEADLINE', ()):
            if k in entry:
                v = entry[k]
                cells.append(f'{k}={v:.4g}' if isinstance(v, float) else f'{k}={v}')
        lines.append(f'  {entry["label"]:<28} ' + ' '.join(cells))
    return lines


def main(args):
    if args.list:
        for name in names():
            m = get(name)
            print(f'{name:<20} {m.FIGURE:<8} {m.TITLE}')
        return 0
    wanted = names() if args.names == ['all'] else args.names
    if not wanted:
        raise UsageError('give a scenario NAME (or all), or --list')
    try:
        modules = [get(n) for n in wanted]
    except KeyError as e:
        raise UsageError(e.args[0]) from None
    from ..scenarios.runner import result_document, run_scenario, write_outputs
    mode = 'ros' if args.ros else 'headless'
    options = {'namespace': args.namespace}
    if args.ros:
        options.update(domain_id=args.domain_id, params_file=args.params_file,
                       timeout=args.timeout)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        for module in modules:
            results = run_scenario(module, mode, args.quick, args.record, **options)
            if _TERMINATED:                  # taken somewhere and not re-raised
                raise Terminated()
            paths = write_outputs(module, results, args.output_dir, mode, args.quick,
                                  plot=not args.no_plot)
            print(f'{module.NAME} ({module.FIGURE}, {mode}): '
                  + ', '.join(str(p) for p in paths.values()))
            print('\n'.join(headlines(module, result_document(module, results, mode))))
    except (Terminated, Exception):
        # Raised in a callback that rclpy called from C++ (a message being built),
        # Terminated reaches here wrapped in another exception: the flag tells.
        if not _TERMINATED:
            raise
        print('vsa_arm scenario: terminated; recordings closed', file=sys.stderr)
        return 143
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0
