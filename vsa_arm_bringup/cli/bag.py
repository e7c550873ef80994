"""record, describe or plot rosbag2 recordings (like ros2 bag record/info, plus a plot)"""

import datetime
import math
import os
from pathlib import Path
import re
import signal
import sys
import time
from types import SimpleNamespace

import yaml

from .base import CliError, UsageError, client, topic_name


def _check(path):
    if not (Path(path) / 'metadata.yaml').is_file():
        raise CliError(f'{path}: not a rosbag2 directory (no metadata.yaml; a recording '
                       'that was killed, not stopped, has none)')


def _reader(path):
    from rosbags.highlevel import AnyReader

    from ..recording import typestore
    _check(path)
    return AnyReader([Path(path)], default_typestore=typestore())


def _stamp(ns):
    t = datetime.datetime.fromtimestamp(ns * 1e-9, datetime.timezone.utc)
    return f'{t:%b %d %Y %H:%M:%S.%f} ({ns * 1e-9:.9f})'


def info_lines(path):
    """What ``ros2 bag info`` prints for the bag at ``path``."""
    _check(path)
    meta = yaml.safe_load((Path(path) / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    size = sum(f.stat().st_size for f in Path(path).iterdir() if f.is_file())
    with _reader(path) as reader:
        connections = sorted(reader.connections, key=lambda c: c.topic)
        width = max((len(c.topic) for c in connections), default=0)
        lines = [
            f'Files:             {", ".join(info["relative_file_paths"])}',
            f'Bag size:          {size / 2 ** 20:.1f} MiB',
            f'Storage id:        {info["storage_identifier"]}',
            f'Duration:          {reader.duration * 1e-9:.9f}s' if reader.message_count
            else 'Duration:          0s',
            f'Start:             {_stamp(reader.start_time)}' if reader.message_count else '',
            f'End:               {_stamp(reader.end_time)}' if reader.message_count else '',
            f'Messages:          {reader.message_count}',
        ]
        for i, c in enumerate(connections):
            head = 'Topic information: ' if i == 0 else ' ' * 19
            lines.append(f'{head}Topic: {c.topic:<{width}} | Type: {c.msgtype} | '
                         f'Count: {c.msgcount} | Serialization Format: cdr')
    return [line for line in lines if line]


def add_info_arguments(p):
    p.add_argument('bag', help='rosbag2 directory')


def info(args):
    """Describe a bag like ``ros2 bag info``."""
    print('\n'.join(info_lines(args.bag)))
    return 0


def series(path, topic, field):
    """(t [s] from the bag's start, values (n, k), labels) of ``field`` on ``topic``.

    ``field`` is a dotted path into the message (e.g. position, data,
    header.stamp.sec); arrays give one column per element, labelled with the
    message's ``name`` entries when it has them (JointState).
    """
    import numpy as np
    times, rows, labels = [], [], None
    with _reader(path) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            known = ', '.join(sorted({c.topic for c in reader.connections}))
            raise CliError(f'{path}: no topic {topic}; topics: {known}')
        start = reader.start_time
        for conn, stamp, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            value = msg
            for part in field.split('.'):
                if not hasattr(value, part):
                    raise UsageError(f'{conn.msgtype} has no field {field!r}')
                value = getattr(value, part)
            values = np.atleast_1d(np.asarray(value, dtype=float))
            if labels is None:
                names = list(getattr(msg, 'name', []) or [])
                labels = names if len(names) == len(values) else \
                    [f'{field}[{i}]' for i in range(len(values))] if len(values) > 1 else [field]
            if len(values) != len(labels):
                continue                  # a message with another length: left out
            times.append((stamp - start) * 1e-9)
            rows.append(values)
    return np.array(times), np.array(rows).reshape(len(rows), -1), labels or [field]


def add_plot_arguments(p):
    p.add_argument('bag', help='rosbag2 directory')
    p.add_argument('topic', help='topic, relative to the namespace or absolute')
    p.add_argument('--field', default='position',
                   help='message field, dotted (default: %(default)s; e.g. data, velocity)')
    p.add_argument('--output', '-o', help='PNG to write (default: <topic>_<field>.png)')


def plot(args):
    """Plot one field of a recorded topic against the bag time into a PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    topic = topic_name(args.topic, args.namespace)
    t, values, labels = series(args.bag, topic, args.field)
    if len(t) == 0:
        raise CliError(f'{args.bag}: no message on {topic} with field {args.field!r}')
    out = args.output or re.sub(r'[^A-Za-z0-9]+', '_', f'{topic}_{args.field}').strip('_') \
        + '.png'
    fig, ax = plt.subplots(figsize=(8, 4), layout='constrained')
    for i, label in enumerate(labels):
        ax.plot(t, values[:, i], lw=1, label=label)
    ax.set_xlabel('t [s] from the start of the bag')
    ax.set_ylabel(args.field)
    ax.set_title(f'{topic} ({args.bag})', fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    print(f'{out}: {len(t)} messages, {len(labels)} series')
    return 0


def add_record_arguments(p):
    p.add_argument('bag', help='rosbag2 directory to create (must not exist)')
    p.add_argument('topics', nargs='*', help='topics (relative to the namespace or '
                   'absolute); default: every topic in the graph')
    p.add_argument('--exclude', action='append', default=None, metavar='PATTERN',
                   help='fnmatch pattern of topics left out with "every topic" (default: '
                        '*/pid_state)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    p.add_argument('--duration', type=float, default=0.0,
                   help='stop after this many seconds (0 = until Ctrl-C or SIGTERM)')


class _Stop(BaseException):    # not an Exception: nothing on its way takes it for an error
    pass


def _raise_stop(_signum, _frame):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)     # one stop; closing is not interrupted
    raise _Stop()


def record(args):
    """Record topics into a rosbag2 directory until Ctrl-C, SIGTERM or --duration."""
    from ..recording import DEFAULT_EXCLUDE, BagRecorder, suite_inputs
    if os.path.exists(args.bag):
        raise UsageError(f'{args.bag} exists already')
    topics = [topic_name(t, args.namespace) for t in args.topics] or None
    exclude = tuple(args.exclude) if args.exclude is not None else DEFAULT_EXCLUDE
    previous = signal.signal(signal.SIGTERM, _raise_stop)
    try:
        with client(args) as arm:
            recorder = BagRecorder(arm.node, args.bag, topics, exclude, args.storage,
                                   inputs=suite_inputs(args.namespace))
            print(f'recording into {args.bag} (Ctrl-C stops)', file=sys.stderr, flush=True)
            end = time.monotonic() + args.duration if args.duration > 0 else math.inf
            try:
                while time.monotonic() < end:
                    arm.executor.spin_once(timeout_sec=0.05)
            except (KeyboardInterrupt, _Stop):
                pass
            finally:
                recorder.close()
            print(recorder.summary(), file=sys.stderr)
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


ACTIONS = [
    SimpleNamespace(name='record', help='record topics into a rosbag2 directory',
                    main=record, add_arguments=add_record_arguments,
                    examples=['vsa_arm bag record run1',
                              'vsa_arm bag record run2 joint_states decoupler/status '
                              '--duration 10']),
    SimpleNamespace(name='info', help='describe a rosbag2 directory like ros2 bag info',
                    main=info, add_arguments=add_info_arguments,
                    examples=['vsa_arm bag info run1']),
    SimpleNamespace(name='plot', help='plot a field of a recorded topic into a PNG',
                    main=plot, add_arguments=add_plot_arguments,
                    examples=['vsa_arm bag plot run1 joint_states --field position',
                              'vsa_arm bag plot run1 joint_stiffness --field data -o k.png']),
]
