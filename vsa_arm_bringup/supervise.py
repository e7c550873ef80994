"""The launcher's node processes: start, watch, apply the death policy, stop.

A process runs one or more nodes (vsa_arm_bringup.suite.process_groups).
Node death policy (``on_exit``): ``stop`` ends the whole suite when any
process exits (a control loop with a missing piece is not safe to leave
running: a dead PID leaves its motor without torque, a dead plant or drive
bridge leaves the PIDs blind); ``restart`` restarts it up to
``max_restarts`` times (for simulation sessions), then stops all. A node
that lives but has stalled gets the same policy through ``stalled(name,
detail)``, which the launcher calls when the node's /diagnostics go silent
or name a stale input for too long (vsa_arm_bringup.watch); in a process of
several nodes the whole process restarts, once however many of its nodes
stalled together (``apply_policy``: a hung process silences them all). A
(re)started process's nodes are judged afresh (``on_start`` tells the
watch, SuiteWatch.started): the reports of the process before it, even
those delivered after the restart, say nothing about the new one, which
needs seconds to import, start ROS and be discovered before its first
report arrives.

Order: processes start in the groups' order with the plant last (no PID sees
a state before every controller runs). They stop together: every process
gets SIGINT at once, so all stop spinning within milliseconds of each other
and none lives on long enough to find its inputs stale (a PID after 0.1 s
without motor_states, the plant after motor_command_timeout). Simulated drives
(drive_sim) stop only after the others have exited, so the bridge's quick stop
on shutdown is answered by drives that still run.

Real time (``realtime_priority``): every node process runs under SCHED_FIFO
at that priority, set before ROS starts in it so that all its threads
inherit it. Where that is not permitted (no root, no CAP_SYS_NICE or
RLIMIT_RTPRIO), it says so once and the process runs as usual.
"""

import os
import signal
import subprocess
import sys
import time

from .suite import DRIVE_NODES, group_command, overrides_file
from .watch import node_of


def report(message):
    """One line of the launcher's own log, on stderr (below a live status line)."""
    start = '\n' if sys.stdout.isatty() else ''
    print(f'{start}[vsa_arm_launch] {message}', file=sys.stderr, flush=True)


class Stop(BaseException):
    """Raised by StopSignals to leave the launcher's loop (not an Exception: no
    ``except Exception`` on its way takes it for an error)."""


class StopSignals:
    """The SIGINT/SIGTERM handler: raises Stop at once until ``defer`` is set, then only
    in ``check()``, between spins (raised inside a callback, a recorder's say, Stop
    would abort the executor's event and be logged as a FATAL callback exception); a
    second signal raises at once (something blocks)."""

    def __init__(self):
        self.received = []
        self.defer = False

    def __call__(self, signum, _frame):
        self.received.append(signal.Signals(signum).name)
        if not self.defer or len(self.received) > 1:
            raise Stop(self.received[-1])

    def check(self):
        if self.received:
            raise Stop(self.received[0])


def describe_exit(code) -> str:
    """'exited with code 1' / 'was killed by SIGKILL' for a Popen returncode."""
    if code < 0:
        try:
            return f'was killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'was killed by signal {-code}'
    return f'exited with code {code}'


def _die_with_parent():
    """Child pre-exec: get SIGTERM if the launcher dies (Linux), own process group."""
    os.setpgrp()
    try:
        import ctypes
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def set_realtime(pid, priority):
    """SCHED_FIFO at ``priority`` for ``pid`` (0: this process); None or the reason it failed."""
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))
        return None
    except (OSError, AttributeError) as exc:   # EPERM without the right; no such call off Linux
        return str(exc)


def stop_processes(procs, grace=5.0):
    """SIGINT, then SIGTERM after ``grace`` s, then SIGKILL; returns when all are gone."""
    procs = list(procs)
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        alive = [p for p in procs if p.poll() is None]
        for proc in alive:
            try:
                proc.send_signal(sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + wait
        while time.monotonic() < end and any(p.poll() is None for p in alive):
            time.sleep(0.01)
        if all(p.poll() is not None for p in procs):
            return


class ProcessSuite:
    """One OS process per group of nodes ({process name: [NodeSpec]}), supervised;
    ``params_files``: one path or a list (later ones win)."""

    def __init__(self, groups, namespace, params_files, on_exit='stop', max_restarts=3,
                 stop_timeout=5.0, realtime_priority=None, on_start=None):
        self.groups = {name: list(specs) for name, specs in groups.items()}
        self.process_of = {s.name: name for name, specs in self.groups.items() for s in specs}
        self.namespace = namespace
        self.overrides = overrides_file({s.name: s.parameters for specs in self.groups.values()
                                         for s in specs}, namespace)
        files = [params_files] if isinstance(params_files, str) else list(params_files)
        self.params_files = [*files, self.overrides]
        self.on_exit = on_exit
        self.max_restarts = max_restarts
        self.stop_timeout = stop_timeout
        self.realtime_priority = realtime_priority
        self.on_start = on_start       # on_start(node names, pid) as a process (re)starts
        self.procs = {}
        self.restarts = {name: 0 for name in self.groups}
        self._realtime_refused = False

    @property
    def nodes(self):
        return list(self.process_of)

    def start(self, name=None, hold=False):
        """Start the process ``name`` (default: all, in order). ``hold``: they import, then
        wait for ``release()`` before starting ROS."""
        for group in ([name] if name else self.groups):
            self.procs[group] = proc = self._spawn(group)
            if self.on_start is not None:
                self.on_start([s.name for s in self.groups[group]], proc.pid)
            if self.realtime_priority is not None:
                refused = set_realtime(proc.pid, self.realtime_priority)
                if refused and not self._realtime_refused:
                    self._realtime_refused = True
                    report(f'--realtime: SCHED_FIFO not permitted ({refused}); running with '
                           f'the normal scheduler')
            if not hold:
                self.release(group)

    def _spawn(self, group):
        return subprocess.Popen(
            group_command(self.groups[group], self.namespace, self.params_files, hold=True),
            stdin=subprocess.PIPE, preexec_fn=_die_with_parent)

    def release(self, name=None, cancel=False):
        """Let held processes start ROS (in order), or with ``cancel`` exit without it."""
        for group in ([name] if name else self.groups):
            proc = self.procs.get(group)
            if proc is None or proc.stdin is None or proc.stdin.closed:
                continue
            try:
                if not cancel:
                    proc.stdin.write(b'start\n')
                proc.stdin.close()
            except BrokenPipeError:
                pass                       # it died meanwhile: poll() reports it

    def poll(self):
        """Apply the death policy to exited processes; an exit code once the suite must stop."""
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None:
                return self.failed(name, describe_exit(code))
        return None

    def process_for(self, name):
        """The process that runs node ``name`` (a status '<node>: <part>', e.g. a drive of
        the bridge, is its node's), or None for a node this suite does not run."""
        return self.process_of.get(node_of(name))

    def stalled(self, name, detail):
        """Node ``name`` lives but does not work (the /diagnostics hook); the death policy
        applies to its process (a node of no process of this suite is only named)."""
        process = self.process_for(name)
        if process is None:
            report(f'{name} stalled: {detail}; not started by this launcher: left alone')
            return None
        return self.failed(process, f'stalled: {detail}', node=name)

    def failed(self, name, what, node=None):
        """Report process ``name`` and restart it or return the suite's exit code (1)."""
        who = self._who(name, node)
        if self.on_exit == 'restart' and self.restarts[name] < self.max_restarts:
            self.restarts[name] += 1
            report(f'{who} {what}; restart {self.restarts[name]}/{self.max_restarts}')
            stop_processes([self.procs[name]], self.stop_timeout)
            self.start(name)
            return None
        report(f'{who} {what}; stopping the suite')
        return 1

    def _who(self, name, node):
        """How a report names process ``name`` (and the node that stalled in it)."""
        members = [s.name for s in self.groups[name]]
        if len(members) == 1:
            return members[0]
        if node is None:
            return f'process {name} ({", ".join(members)})'
        return f'{node} (process {name}: {", ".join(members)})'

    def stop(self):
        """Stop every process at once (see stop_processes), simulated drives after the
        rest; remove the overrides file."""
        self.release(cancel=True)
        drives = {name for name, specs in self.groups.items()
                  if all(s.name in DRIVE_NODES for s in specs)}
        stop_processes([p for n, p in self.procs.items() if n not in drives], self.stop_timeout)
        stop_processes([p for n, p in self.procs.items() if n in drives], self.stop_timeout)
        os.unlink(self.overrides)


class InProcessSuite:
    """--single-process: the nodes live on the launcher's executor; a node that raises
    ends the spin loop itself, and a stalled one stops the suite (no restart in-process)."""

    def __init__(self, nodes):
        self.nodes = nodes

    def process_for(self, name):
        return name

    def poll(self):
        return None

    def stalled(self, name, detail):
        report(f'{name} stalled: {detail}; stopping the suite')
        return 1

    def stop(self):
        pass


def apply_policy(running, watch, now):
    """One check of the suite (a ProcessSuite or InProcessSuite) and its SuiteWatch at
    ``now`` [s, the watch's clock]: the death policy for every process that exited, then
    for every process with a stalled node, once per process; the suite's exit code once it
    must stop, else None."""
    failed = running.poll()
    judged = set()
    for name, detail in watch.stalled(now):
        process = running.process_for(name)
        if failed is not None or (process is not None and process in judged):
            continue
        judged.add(process)
        failed = running.stalled(name, detail)
        watch.forget(name)
    return failed
