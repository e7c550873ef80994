"""CPU of every executor callback of a process, for the ``callbacks_*`` benchmarks.

Where a loop's CPU per cycle goes: each subscription and timer callback of
the process's nodes is wrapped (after the node is built, before the executor
takes it) to add its thread CPU time (``time.thread_time``) to a counter of
its own. A callback run inside another one (a polled input, taken by the
timer that needs it: ros_common.PolledInputs) counts apart, and its time is
taken off its caller's, so the counters add up to the time spent in
callbacks. Whatever the main thread spends outside them is rclpy's executor
and the middleware called from it.

SIGUSR1 writes a snapshot, ``<dir>/<pid>-<n>.json``: {'t': monotonic s,
'main_cpu_s': the main thread's CPU s, 'callbacks': {label: [calls, self
CPU s]}}. The benchmark takes one at the start and one at the end of its
window and differences them (``window``).
"""

import json
import os
import signal
import time


class CallbackTimer:
    """Counters of self CPU time per callback label (see the module docstring)."""

    def __init__(self):
        self.counts = {}            # label -> [calls, self CPU s]
        self._stack = []            # CPU s of nested callbacks, per running callback

    def wrap(self, label, callback):
        entry = self.counts.setdefault(label, [0, 0.0])
        stack, clock = self._stack, time.thread_time

        def timed(*args):
            stack.append(0.0)
            t0 = clock()
            try:
                return callback(*args)
            finally:
                spent = clock() - t0
                nested = stack.pop()
                entry[0] += 1
                entry[1] += spent - nested
                if stack:
                    stack[-1] += spent
        return timed

    def instrument(self, node):
        """Wrap every subscription (polled ones too) and timer callback of ``node``."""
        name = node.get_name()
        for sub in list(node._subscriptions):
            sub.callback = self.wrap(f'{name}: {sub.topic_name.rsplit("/", 1)[-1]}',
                                     sub.callback)
        for timer in list(node._timers):
            timer.callback = self.wrap(f'{name}: timer {timer.timer_period_ns * 1e-9:g} s',
                                       timer.callback)
        return node

    def snapshot(self):
        return {'t': time.monotonic(), 'main_cpu_s': time.thread_time(),
                'callbacks': {k: list(v) for k, v in self.counts.items()}}


def install(directory):
    """A CallbackTimer whose snapshot SIGUSR1 writes into ``directory`` (main thread)."""
    timer = CallbackTimer()
    written = [0]

    def on_signal(_signum, _frame):
        written[0] += 1
        path = os.path.join(directory, f'{os.getpid()}-{written[0]}.json')
        with open(path + '.tmp', 'w') as f:
            json.dump(timer.snapshot(), f)
        os.replace(path + '.tmp', path)
    signal.signal(signal.SIGUSR1, on_signal)
    return timer


def window(first, last, cycles):
    """{'main_us', 'callbacks_us', 'outside_us', 'per_callback': {label: {'us', 'calls'}}}
    per cycle between two snapshots of one process."""
    per = {}
    for label, (calls, cpu) in last['callbacks'].items():
        calls0, cpu0 = first['callbacks'].get(label, (0, 0.0))
        per[label] = {'us': (cpu - cpu0) / cycles * 1e6, 'calls': (calls - calls0) / cycles}
    main = (last['main_cpu_s'] - first['main_cpu_s']) / cycles * 1e6
    inside = sum(v['us'] for v in per.values())
    return {'main_us': main, 'callbacks_us': inside, 'outside_us': main - inside,
            'per_callback': dict(sorted(per.items(), key=lambda kv: -kv[1]['us']))}
