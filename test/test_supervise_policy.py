"""The launcher's death policy over its processes and their /diagnostics (pure: fake processes).

Pins (vsa_arm_bringup.supervise.apply_policy with ProcessSuite and SuiteWatch):
- a process that exited is restarted once, and its nodes are judged afresh:
  the new process may take longer than the silence timeout to send its
  first reports (import, ROS start, discovery), and is not judged silent by
  the last reports of the process before it, not even by those delivered
  after the restart;
- a hung process whose nodes all fall silent together is restarted once,
  not once per node;
- a restarted process that hangs again is judged from its own reports;
- a node's part statuses ('<node>: <part>', e.g. a drive of the bridge) go
  with the node: they restart its process with it, once, and are forgotten
  when it restarts; a silent reporter of no process of the suite is named and
  left alone;
- ``on_start`` gets the process's node names and its pid, at the first start
  and at every restart.
"""

import io
import signal

import pytest

from vsa_arm_bringup.suite import NodeSpec
from vsa_arm_bringup.supervise import ProcessSuite, apply_policy
from vsa_arm_bringup.watch import SuiteWatch

SILENCE = 3.0                    # s, the launcher's default stall timeout
CONTROL = ['decoupler', 'shoulder_m1_pid', 'estimator']
PLANT = ['joint_sim']


class FakeProcess:
    """What ProcessSuite uses of a Popen: poll, send_signal, stdin, pid."""

    _pids = iter(range(1000, 2000))

    def __init__(self):
        self.returncode = None
        self.stdin = io.BytesIO()
        self.pid = next(self._pids)

    def poll(self):
        return self.returncode

    def send_signal(self, sig):
        if self.returncode is None:
            self.returncode = -sig


class FakeSuite(ProcessSuite):
    """A ProcessSuite whose processes are FakeProcess objects."""

    def _spawn(self, group):
        return FakeProcess()


@pytest.fixture
def suite():
    started = []
    groups = {'control': [NodeSpec(n, 'm', 'C') for n in CONTROL],
              'plant': [NodeSpec(n, 'm', 'C') for n in PLANT]}
    watch = SuiteWatch(PLANT, silence_timeout=SILENCE, stale_timeout=2 * SILENCE)

    def on_start(names, pid):
        started.append((list(names), pid))
        watch.started(names, pid)
    running = FakeSuite(groups, '/vsa_arm', [], on_exit='restart', max_restarts=20,
                        on_start=on_start)
    running.start()
    yield running, watch, started
    running.stop()


def report_all(running, watch, t, names, pid=None):
    """A report of each node at ``t`` from its process now (or process ``pid``)."""
    for name in names:
        process = running.procs[running.process_of[name]]
        watch.update(t, name, 0, 'running', {'pid': str(pid or process.pid)})


def run(running, watch, t_from, t_to, speaking, step=0.05):
    """apply_policy every ``step`` s over [t_from, t_to), the nodes ``speaking(t)`` names
    reporting once a second."""
    steps = round((t_to - t_from) / step)
    for i in range(steps):
        t = t_from + i * step
        if abs(t - round(t)) < step / 2:
            report_all(running, watch, t, speaking(t))
        assert apply_policy(running, watch, t) is None


def test_on_start_names_the_process_nodes_at_start_and_restart(suite, capsys):
    running, watch, started = suite
    first = running.procs['control']
    assert started == [(CONTROL, first.pid), (PLANT, running.procs['plant'].pid)]
    first.returncode = 0
    assert apply_policy(running, watch, 0.0) is None
    second = running.procs['control']
    assert started[2:] == [(CONTROL, second.pid)] and second.pid != first.pid
    assert 'process control (decoupler, shoulder_m1_pid, estimator) exited with code 0; ' \
        'restart 1/20' in capsys.readouterr().err


def test_a_process_that_exited_is_restarted_once_and_its_new_nodes_judged_afresh(suite):
    running, watch, _ = suite
    report_all(running, watch, 0.0, CONTROL + PLANT)
    first = running.procs['control']
    first.returncode = -signal.SIGTERM                 # ended at 0.5 s
    run(running, watch, 0.5, 0.6, lambda t: PLANT)
    assert running.restarts == {'control': 1, 'plant': 0}
    second = running.procs['control']
    assert second is not first
    report_all(running, watch, 0.6, CONTROL, pid=first.pid)   # the old one's, delivered late
    # The new process needs 5 s to report (a loaded machine); the plant reports on.
    run(running, watch, 0.6, 5.6, lambda t: PLANT)
    run(running, watch, 5.6, 12.0, lambda t: CONTROL + PLANT)
    assert running.restarts == {'control': 1, 'plant': 0}
    assert running.procs['control'] is second and second.poll() is None


def test_a_hung_process_is_restarted_once_however_many_of_its_nodes_fall_silent(suite, capsys):
    running, watch, _ = suite
    report_all(running, watch, 0.0, CONTROL + PLANT)
    first = running.procs['control']
    run(running, watch, 0.0, SILENCE + 0.5, lambda t: PLANT if t > 0.0 else [])
    assert running.restarts == {'control': 1, 'plant': 0}
    assert first.poll() == -signal.SIGINT                # stopped, then a new one started
    err = capsys.readouterr().err
    assert err.count('stalled: no /diagnostics for') == 1
    # The new one reports, then hangs as well: judged from its own reports.
    run(running, watch, 4.0, 6.0, lambda t: CONTROL + PLANT)
    run(running, watch, 6.0, 6.0 + SILENCE + 0.5, lambda t: PLANT)
    assert running.restarts == {'control': 2, 'plant': 0}
    assert capsys.readouterr().err.count('stalled: no /diagnostics for') == 1


def test_part_statuses_go_with_their_node_and_a_foreign_reporter_is_left_alone(suite, capsys):
    running, watch, _ = suite
    part = 'joint_sim: shoulder_m1 drive'
    for name in CONTROL + PLANT + [part, 'someone_else']:
        watch.update(0.0, name, 0, 'running', {})
    first = running.procs['plant']
    run(running, watch, 0.0, SILENCE + 0.5, lambda t: CONTROL if t > 0.0 else [])
    assert running.restarts == {'control': 0, 'plant': 1} and first.poll() is not None
    err = capsys.readouterr().err
    assert err.count('; restart 1/20') == 1
    assert 'someone_else stalled: no /diagnostics for 3.0 s; not started by this launcher: ' \
        'left alone' in err
    assert part not in watch.nodes
    run(running, watch, 4.0, 12.0, lambda t: CONTROL + PLANT)   # the new plant, no parts
    assert running.restarts == {'control': 0, 'plant': 1}
