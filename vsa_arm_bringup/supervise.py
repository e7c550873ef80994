"""The launcher's node processes: start, watch, apply the death policy, stop.

Node death policy (``on_exit``): ``stop`` ends the whole suite when any node
exits (a control loop with a missing piece is not safe to leave running: a
dead PID leaves its motor without torque, a dead plant or drive bridge
leaves the PIDs blind); ``restart`` restarts it up to ``max_restarts`` times
(for simulation sessions), then stops all. A node that lives but has stalled
gets the same policy through ``stalled()``: the hook for the /diagnostics
watcher (a node names its stale inputs and missed cycles there).
"""

import os
import signal
import subprocess
import sys
import time

from .suite import overrides_file


def report(message):
    """One line of the launcher's own log, on stderr (below a live status line)."""
    start = '\n' if sys.stdout.isatty() else ''
    print(f'{start}[vsa_arm_launch] {message}', file=sys.stderr, flush=True)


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
            time.sleep(0.02)
        if all(p.poll() is not None for p in procs):
            return


class ProcessSuite:
    """One OS process per node, supervised."""

    def __init__(self, specs, namespace, params_file, on_exit='stop', max_restarts=3,
                 stop_timeout=5.0):
        self.specs = {s.name: s for s in specs}
        self.namespace = namespace
        self.overrides = overrides_file({s.name: s.parameters for s in specs}, namespace)
        self.params_files = [params_file, self.overrides]
        self.on_exit = on_exit
        self.max_restarts = max_restarts
        self.stop_timeout = stop_timeout
        self.procs = {}
        self.restarts = {name: 0 for name in self.specs}

    def start(self, name=None):
        for spec in ([self.specs[name]] if name else self.specs.values()):
            self.procs[spec.name] = subprocess.Popen(
                spec.command(self.namespace, self.params_files), preexec_fn=_die_with_parent)

    def poll(self):
        """Apply the death policy to exited nodes; an exit code once the suite must stop."""
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None:
                return self.failed(name, describe_exit(code))
        return None

    def stalled(self, name, detail):
        """A node lives but does not work (the /diagnostics hook); the death policy applies."""
        return self.failed(name, f'stalled: {detail}')

    def failed(self, name, what):
        """Report ``name`` and restart it or return the suite's exit code (1)."""
        if self.on_exit == 'restart' and self.restarts[name] < self.max_restarts:
            self.restarts[name] += 1
            report(f'{name} {what}; restart {self.restarts[name]}/{self.max_restarts}')
            stop_processes([self.procs[name]], self.stop_timeout)
            self.start(name)
            return None
        report(f'{name} {what}; stopping the suite')
        return 1

    def stop(self):
        """Stop every child (see stop_processes) and remove the overrides file."""
        stop_processes(self.procs.values(), self.stop_timeout)
        os.unlink(self.overrides)


class InProcessSuite:
    """--single-process: the nodes live on the launcher's executor; a node that raises
    ends the spin loop itself, and a stalled one stops the suite (no restart in-process)."""

    def __init__(self, nodes):
        self.nodes = nodes

    def poll(self):
        return None

    def stalled(self, name, detail):
        report(f'{name} stalled: {detail}; stopping the suite')
        return 1

    def stop(self):
        pass
