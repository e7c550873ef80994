"""Plumbing for benchmarks/run.py: the registry, processes, /proc sampling, probes, statistics.

Nothing here is imported by the package or the tests. Every ROS process a
benchmark starts is a child of the run's process, on its ROS_DOMAIN_ID with
localhost discovery, logging to a file, and is stopped by its own PID
(SIGINT, then SIGTERM, then SIGKILL).
"""

from dataclasses import dataclass, field
import math
import os
import subprocess
import sys
import time
import traceback

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions

from vsa_arm_bringup.environment import default_discovery_range
from vsa_arm_control.config import NAMESPACE, find_params_file
from vsa_arm_bringup.suite import overrides_file
from vsa_arm_bringup.supervise import stop_processes
from vsa_arm_control.ros_common import make_executor

HERE = os.path.dirname(os.path.abspath(__file__))
CHILD_ENVIRONMENT = dict(os.environ)    # as run.py set it, before Ros below converts it
CLK_TCK = os.sysconf('SC_CLK_TCK')
PAGE = os.sysconf('SC_PAGE_SIZE')

# --- the registry --------------------------------------------------------------

BENCHMARKS = {}     # name -> (function, kwargs, quick)


def register(name, fn, quick=True, **kwargs):
    """``fn(ctx, **kwargs) -> dict`` as benchmark ``name`` (quick=False: full runs only)."""
    BENCHMARKS[name] = (fn, kwargs, quick)


def benchmark(name, quick=True, **kwargs):
    """Decorator form of ``register``."""
    def wrap(fn):
        register(name, fn, quick, **kwargs)
        return fn
    return wrap


@dataclass
class Context:
    """What a benchmark gets: the window length, quick or not, the executor, a log
    directory, and helpers whose processes and contexts are cleaned up after it."""

    duration: float
    quick: bool
    executor: str
    log_dir: str
    _cleanup: list = field(default_factory=list)

    def children(self):
        c = Children(self.log_dir)
        self._cleanup.append(c.stop)
        return c

    def ros(self, executor=None):
        r = Ros(executor or self.executor)
        self._cleanup.append(r.close)
        return r

    def files(self, overrides):
        """params_files(overrides), the temp file removed afterwards."""
        files = params_files(overrides)
        self._cleanup.append(lambda: os.unlink(files[1]))
        return files

    def cleanup(self):
        while self._cleanup:
            try:
                self._cleanup.pop()()
            except Exception:  # noqa: BLE001 - keep cleaning up
                traceback.print_exc()


# --- statistics ----------------------------------------------------------------

def fmt(v, digits=0):
    """A figure as text; '-' for None or nan."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return '-'
    return f'{v:.{digits}f}'


def percentile(values, p):
    """Linear-interpolated percentile (p in [0, 100]) of a list; nan when empty."""
    if not values:
        return math.nan
    s = sorted(values)
    pos = (len(s) - 1) * p / 100.0
    lo = int(math.floor(pos))
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def summary_us(values_ns):
    """{'n', 'p50_us', 'p90_us', 'p99_us', 'max_us'} of durations in ns."""
    us = [v * 1e-3 for v in values_ns]
    return {'n': len(us), 'p50_us': percentile(us, 50), 'p90_us': percentile(us, 90),
            'p99_us': percentile(us, 99), 'max_us': max(us) if us else math.nan}


def machine_state():
    """Load averages, uptime, CPU count, python and rclpy versions."""
    with open('/proc/loadavg') as f:
        load = [float(v) for v in f.read().split()[:3]]
    with open('/proc/uptime') as f:
        up = float(f.read().split()[0])
    try:
        from importlib.metadata import version
        rclpy_version = version('ros-jazzy-rclpy')
    except Exception:  # noqa: BLE001
        rclpy_version = 'unknown'
    model = ''
    try:
        with open('/proc/cpuinfo') as f:
            model = next((line.split(':', 1)[1].strip() for line in f
                          if line.startswith('model name')), '')
    except OSError:
        pass
    return {'loadavg_1_5_15': load, 'uptime_s': round(up), 'cpus': os.cpu_count(),
            'cpu_model': model, 'python': sys.version.split()[0], 'rclpy': rclpy_version}


# --- /proc ---------------------------------------------------------------------------

def stat_fields(pid):
    """The fields of /proc/<pid>/stat after the command name: state is [0], the
    session id [3], utime and stime [11] and [12] (ticks)."""
    with open(f'/proc/{pid}/stat') as f:
        return f.read().rsplit(')', 1)[1].split()


def _processes():
    """{pid: (state, session id, utime + stime [ticks])} of every process now."""
    out = {}
    for entry in filter(str.isdigit, os.listdir('/proc')):
        try:
            fields = stat_fields(entry)
            out[int(entry)] = (fields[0], int(fields[3]), int(fields[11]) + int(fields[12]))
        except (OSError, ValueError, IndexError):
            pass                            # gone meanwhile
    return out


def command_line(pid):
    """A process's command line (160 characters at most), '' once it is gone."""
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            return f.read().replace(b'\0', b' ').decode(errors='replace').strip()[:160]
    except OSError:
        return ''


def busy_processes(window_s=1.0, above_core=0.1):
    """{pid: (CPU [core] over ``window_s``, command line)} of the other processes busier
    than ``above_core``: what would slow a benchmark down (a hung node spinning, a build)."""
    before, t0 = _processes(), time.monotonic()
    time.sleep(window_s)
    after, dt = _processes(), time.monotonic() - t0
    busy = {}
    for pid, (_state, _session, ticks) in after.items():
        if pid in before and pid != os.getpid():
            core = (ticks - before[pid][2]) / CLK_TCK / dt
            if core > above_core:
                busy[pid] = (round(core, 2), command_line(pid))
    return busy


def session_members(session):
    """{pid: command line} of the live (not zombie) processes of session ``session`` (each
    node process the launcher starts has a process group of its own, not a session)."""
    return {pid: command_line(pid) for pid, (state, sid, _t) in _processes().items()
            if sid == session and state != 'Z'}


def cpu_seconds(pid):
    """User + system CPU seconds of a process (its threads included)."""
    fields = stat_fields(pid)
    return (int(fields[11]) + int(fields[12])) / CLK_TCK   # utime, stime


def memory_mb(pid):
    """{'rss_mb', 'peak_rss_mb'} from /proc/<pid>/status."""
    out = {}
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                out['rss_mb'] = int(line.split()[1]) / 1024.0
            elif line.startswith('VmHWM:'):
                out['peak_rss_mb'] = int(line.split()[1]) / 1024.0
    return out


class CpuWindow:
    """CPU share (fraction of one core) of several processes over a window."""

    def __init__(self, pids: dict):
        self.pids = dict(pids)            # label -> pid
        self.start_cpu = {k: cpu_seconds(p) for k, p in self.pids.items()}
        self.start_wall = time.monotonic()

    def finish(self):
        wall = time.monotonic() - self.start_wall
        out = {}
        for label, pid in self.pids.items():
            entry = {'cpu_core': (cpu_seconds(pid) - self.start_cpu[label]) / wall}
            entry.update(memory_mb(pid))
            out[label] = entry
        return out


# --- parameters and processes -----------------------------------------------------

def params_files(overrides: dict):
    """[installed config, a temp file with ``overrides`` {node: {param: value}}]."""
    return [str(find_params_file()), overrides_file(overrides, NAMESPACE)]


def params_args(files):
    """``--ros-args --params-file F ...`` for these params files (later ones win)."""
    return ['--ros-args'] + [a for f in files for a in ('--params-file', f)]


class Children:
    """Child processes started by a benchmark; stopped by their PIDs only."""

    def __init__(self, log_dir):
        self.log_dir = log_dir
        self.procs = {}

    def start(self, label, argv, env=None):
        log = open(os.path.join(self.log_dir, f'{label}.log'), 'ab')
        self.procs[label] = subprocess.Popen(
            argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            env=dict(CHILD_ENVIRONMENT, **(env or {})))
        log.close()
        return self.procs[label]

    def pids(self):
        return {label: p.pid for label, p in self.procs.items()}

    def check_alive(self):
        dead = {k: p.returncode for k, p in self.procs.items() if p.poll() is not None}
        if dead:
            raise RuntimeError(f'benchmark process(es) exited early: {dead} '
                               f'(logs in {self.log_dir})')

    def stop(self):
        stop_processes(self.procs.values(), grace=5.0)
        self.procs = {}


def node_proc_argv(*args):
    """argv of benchmarks/node_proc.py (nodes in one process, see there)."""
    return [sys.executable, os.path.join(HERE, 'node_proc.py'), *args]


# --- the probe side (in run.py's own process) --------------------------------------

class Ros:
    """A private context + executor in this process, spun with spin_once. Its participant
    is set up as the suite's own tools are (environment.default_discovery_range, left in
    this process's environment: rcl reads it at init, Fast DDS when the first node makes
    the participant); the benchmark's children get CHILD_ENVIRONMENT instead (a variant
    such as VSA_ARM_TRANSPORT=shm chooses their own)."""

    def __init__(self, executor_kind=None):
        default_discovery_range()
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.executor = make_executor(self.context, executor_kind)
        self.nodes = []

    def node(self, name, namespace=NAMESPACE):
        node = Node(name, namespace=namespace, context=self.context)
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_for(self, seconds, every=None):
        """Spin ``seconds``; call ``every()`` (returns nothing) between callbacks."""
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            self.executor.spin_once(timeout_sec=min(0.005, left))
            if every is not None:
                every()

    def spin_until(self, predicate, timeout):
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def measure(self, procs, duration, clear=(), warm_up=1.0, every=None, extra_pids=None):
        """The measurement every ROS benchmark makes once its processes answer: spin
        ``warm_up`` s, empty the ``clear`` lists (recorders, send logs), spin
        ``duration`` s inside a CpuWindow over the children (and ``extra_pids``
        {label: pid}); return its usage. ``every`` runs between callbacks."""
        procs.check_alive()
        self.spin_for(warm_up, every)
        for recorded in clear:
            recorded.clear()
        window = CpuWindow({**procs.pids(), **(extra_pids or {})})
        self.spin_for(duration, every)
        usage = window.finish()
        procs.check_alive()
        return usage

    def close(self):
        """Shut down (once; the Context's cleanup calls it again)."""
        if self.executor is None:
            return
        self.executor.shutdown()
        self.executor = None
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Rows(list):
    """(receive time ns, stamp ns, msg) per message; ``.subscription`` feeds it."""


def recorder(node, msg_type, topic, depth=1000):
    """Subscribe; returns a Rows list of (receive time ns, stamp ns, msg)."""
    rows = Rows()

    def on_msg(msg):
        rows.append((time.time_ns(), stamp_ns(msg), msg))
    rows.subscription = node.create_subscription(msg_type, topic, on_msg,
                                                 QoSProfile(depth=depth))
    return rows


def raw_recorder(node, msg_type, topic, depth=1000):
    """Subscribe raw (no message objects); a Rows list of (receive time ns, bytes)."""
    rows = Rows()
    rows.subscription = node.create_subscription(
        msg_type, topic, lambda raw: rows.append((time.time_ns(), raw)), QoSProfile(depth=depth),
        raw=True)
    return rows


def period_stats(stamps_ns, rate_hz, tolerance_s=0.5e-3):
    """Loop-rate figures from the publish stamps of consecutive steps."""
    period_ns = 1e9 / rate_hz
    stamps = sorted(set(stamps_ns))
    if len(stamps) < 3:
        return {'error': 'fewer than 3 steps received'}
    diffs = [b - a for a, b in zip(stamps, stamps[1:])]
    errors = [abs(d - period_ns) for d in diffs]
    span = stamps[-1] - stamps[0]
    expected = int(round(span / period_ns)) + 1
    # A lost cycle is a period that is not on time either: count against expected.
    on_time = sum(1 for e in errors if e < tolerance_s * 1e9)
    return {
        'rate_nominal_hz': rate_hz,
        'rate_achieved_hz': (len(stamps) - 1) / (span * 1e-9),
        'steps_received': len(stamps),
        'steps_expected': expected,
        'lost_cycles': expected - len(stamps),
        'on_time_fraction': on_time / max(expected - 1, 1),
        'period_error_p50_us': percentile(errors, 50) * 1e-3,
        'period_error_p99_us': percentile(errors, 99) * 1e-3,
        'period_error_max_us': max(errors) * 1e-3,
    }
