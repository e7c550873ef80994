"""A node's health on ``/diagnostics`` (rclpy glue around vsa_arm_control.health).

    self.health = NodeHealth(self, LoopHealth(rate_hz, [Input('motor_states', 0.1)]))
    self.health.cycle(t)                      # in the loop, t = the node clock [s]
    self.health.received('motor_states', t)

Publishes diagnostic_msgs/DiagnosticArray on the absolute ``/diagnostics``
(the ROS convention: every node, one topic, read by rqt_robot_monitor,
diagnostic_aggregator or ``vsa_arm echo /diagnostics``), one
DiagnosticStatus named by the node's fully qualified name:

* every ``period`` s (1 Hz) on the steady clock, so a node whose simulated
  time stands still still reports, and a silent node is a hung one;
* at once when the level changes (OK -> WARN -> ERROR and back), checked at
  most every ``check_period`` s from the loop (``cycle``) and from the
  node's own watchdog (``check``), or when the set of *late* inputs changes
  (health.Input.late). A stalled sender is thus named within check_period
  plus the input's late age (or its timeout, without one). ERROR is also
  logged (and its end, at info), and so is an input turning late (WARN,
  at most once a second per input, and its return at info); other WARNs (an
  input awaited, missed cycles) only go to /diagnostics: the launcher's
  status line warns about them, throttled.

Every report also carries ``pid``, the id of the node's process: the launcher
tells a restarted process's reports from its predecessor's, which may still
be on their way (vsa_arm_bringup.watch).

``extra(new_window)`` adds node-specific (key, value) pairs to each report
(joint_sim: the real-time factor over the window, simulated time);
``new_window`` is True for the periodic report, which closes the window.
``clock()`` [s] replaces the node clock as the loop's time (the decoupler on
the plant's stamps). ``input_clock()`` is the inputs'
time [s] when it is not the node clock.
"""

import os
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

from .health import ERROR, LEVEL_NAMES
from .inputs import Throttle
from .ros_common import clock_ns

DIAGNOSTICS_TOPIC = '/diagnostics'
REPORT_PERIOD_S = 1.0
CHECK_PERIOD_S = 0.02
LATE_LOG_PERIOD_S = 1.0


def steady_clock() -> Clock:
    """A monotonic clock for timers that must run whatever use_sim_time says."""
    return Clock(clock_type=ClockType.STEADY_TIME)


class NodeHealth:
    """One LoopHealth of ``node``, published on /diagnostics (see the module docstring)."""

    def __init__(self, node, health, extra=None, input_clock=None, period=REPORT_PERIOD_S,
                 check_period=CHECK_PERIOD_S, log=True, clock=None, log_late=None):
        self.node = node
        self.core = health
        self.extra = extra or (lambda new_window: ())
        self.input_clock = input_clock
        self.check_period = check_period
        self.log = log
        self.log_late = log if log_late is None else log_late
        self.name = node.get_fully_qualified_name()
        self.clock = node.get_clock()
        self._clock_s = clock
        self.level = None                    # the last published level
        self.late_inputs = ()                    # the late inputs last published
        self._late_log = Throttle(LATE_LOG_PERIOD_S)
        self._late_logged = set()            # late inputs whose warning was logged
        self._next_check = 0.0               # time.monotonic()
        self._pid = KeyValue(key='pid', value=str(os.getpid()))
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.timer = node.create_timer(period, self.publish, clock=steady_clock())

    def now(self) -> float:
        """The loop's time [s]: the node clock (simulated under use_sim_time) or ``clock()``."""
        return self._clock_s() if self._clock_s is not None else clock_ns(self.clock) * 1e-9

    def cycle(self, t=None):
        """One loop cycle at ``t`` (default: now); checks the level at most every check_period."""
        self.core.cycle(self.now() if t is None else t)
        if time.monotonic() >= self._next_check:
            self.check()

    def received(self, name, t=None):
        self.core.received(name, self.now() if t is None else t)

    def check(self):
        """Publish at once if the level changed since the last report."""
        self._next_check = time.monotonic() + self.check_period
        now = self.now()
        input_now = self._input_now(now)
        level, message = self.core.level(now, input_now)
        if level != self.level or tuple(self.core.late_inputs(input_now)) != self.late_inputs:
            self.publish(new_window=False, judged=(level, message))

    def _input_now(self, now):
        return now if self.input_clock is None else self.input_clock()

    def publish(self, new_window=True, judged=None):
        """One DiagnosticArray now; the periodic one also starts a new counting window."""
        now = self.now()
        report = self.core.report(now, self._input_now(now), new_window, self.extra(new_window))
        if judged is not None and judged[0] != report.level:
            report = report._replace(level=judged[0], message=judged[1])
        late = self.core.late_inputs(self._input_now(now))
        if self.log and report.level != self.level:
            self._log_change(report)
        if self.log_late and tuple(late) != self.late_inputs:
            self._log_late(late)
        self.level, self.late_inputs = report.level, tuple(late)
        msg = DiagnosticArray()
        msg.header.stamp = self.clock.now().to_msg()
        msg.status = [DiagnosticStatus(
            level=bytes([report.level]), name=self.name, message=report.message,
            hardware_id='',
            values=[*(KeyValue(key=k, value=v) for k, v in report.values), self._pid])]
        self.publisher.publish(msg)

    def _log_change(self, report):
        text = f'health {LEVEL_NAMES[report.level]}: {report.message}'
        if report.level >= ERROR:
            self.node.get_logger().error(text)
        elif self.level is not None and self.level >= ERROR:
            self.node.get_logger().info(text)

    def _log_late(self, late):
        logger = self.node.get_logger()
        for name, age in late.items():
            if name not in self.late_inputs and self._late_log.due(name, time.monotonic()):
                logger.warning(self.core.inputs[name].late_text(age))
                self._late_logged.add(name)
        for name in self._late_logged - set(late):
            logger.info(f'{name} on time again')
            self._late_logged.discard(name)
