"""joint_sim's health on /diagnostics (rclpy glue: vsa_arm_control.diagnostics for the plant).

* steps, against ``step_rate``, on the wall clock: missed steps are the
  simulated time the machine lost (none in lockstep: as fast as it goes);
* each motor's command age: free-running in simulated time (the states
  since the one the command answers, the rule sim_core applies), in
  lockstep on the wall clock (a PID that stopped answering stalls the plant,
  and is named after motor_command_timeout);
* the fault (an ERROR until ~/reset), the real-time factor over the
  report's window (simulated seconds per wall second) and the simulated time.
"""

import time

from vsa_arm_control.diagnostics import NodeHealth
from vsa_arm_control.health import Input, LoopHealth
from vsa_arm_control.rates import INPUT_LATE_S
from .plant import MOTORS


class SimHealth:
    """The NodeHealth of a JointSimNode around its SimCore ``core``."""

    def __init__(self, node, core, lockstep, command_timeout):
        self.core = core
        self.lockstep = lockstep
        self.period_s = 1.0 / core.step_rate
        self.health = NodeHealth(
            node, LoopHealth(None if lockstep else core.step_rate,
                             [Input(m, command_timeout, late=INPUT_LATE_S, source=f'{m}_pid')
                              for m in MOTORS]),
            extra=self._extra, input_clock=None if lockstep else self._state_time,
            clock=time.monotonic)
        self._received = self.health.core.received
        self._mark = (time.monotonic(), core.time_ns)    # start of the real-time window

    def _state_time(self):
        return self.core.state_index * self.period_s

    def commanded(self, motors, index):
        """Commands for ``motors`` that answer state ``index`` arrived."""
        t = time.monotonic() if self.lockstep else index * self.period_s
        for motor in motors:
            self._received(motor, t)

    def stepped(self, now):
        """A step at ``now`` [s, time.monotonic()]."""
        self.health.core.fault = self.core.fault
        self.health.cycle(now)

    def waiting(self):
        """Lockstep, no step for a while: judge the command ages now (a stalled PID)."""
        self.health.check()

    def configure(self, values):
        for motor in MOTORS:
            self.health.core.set_timeout(motor, values['motor_command_timeout'])

    def _extra(self, new_window):
        wall, sim_ns = time.monotonic(), self.core.time_ns
        rtf = (sim_ns - self._mark[1]) * 1e-9 / max(wall - self._mark[0], 1e-9)
        if new_window:
            self._mark = (wall, sim_ns)
        self.health.core.fault = self.core.fault
        return [('real_time_factor', rtf), ('sim_time_s', sim_ns * 1e-9),
                ('fault', self.core.fault)]
