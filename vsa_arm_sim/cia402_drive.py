"""One simulated CiA 402 servo drive (pure: no bus, no rclpy, times as arguments).

What a Copley-class drive does with the process data the bridge sends, in the
drive's own units (counts, per mille) and its own direction ("drive frame":
positive torque increases the count):

* the power state machine of vsa_arm_hw.cia402 (the same table the bridge
  uses), driven by controlwords applied at SYNC; an illegal command is
  ignored and reported (``rejected``, EMCY 0xFF01);
* modes 8 (CSP: an internal position loop follows the SYNC targets,
  interpolated linearly over the SYNC period, with velocity feed-forward from
  the interpolation) and 10 (CST: the target torque); software position limits
  (0x607D: targets clamped in CSP, outward torque cut in CST) and max torque
  (0x6072); following error (0x6065 window for 0x6066 ms) faults in CSP;
* quick stop: the position loop tracks a stop at the quick stop deceleration
  (0x6085) and holds there (0x605A 5-8) or then disables (1-4);
* fault: fault reaction (0x605E: 0 torque off at once, 2 stop on the quick
  stop ramp first), then fault until a fault reset edge, error
  code 0x603F, EMCY on entry and an EMCY error reset on leaving;
* communication loss: the heartbeat consumer (0x1016) watches the host's
  heartbeat once it has seen one; on timeout EMCY 0x8130 and the 0x6007
  reaction (1 fault, 2 disable voltage, 3 quick stop).

The runtime (vsa_arm_sim.drive_sim) moves frames and steps the plant; this
class only turns inputs and the measured motor state into a torque.
"""

from dataclasses import dataclass
import math

from vsa_arm_hw import cia402 as ds
from vsa_arm_hw.cia402 import State as S
from vsa_arm_hw.scaling import AxisScaling


@dataclass(frozen=True)
class PositionLoopGains:
    """The drive's position loop in output-shaft units (drive firmware, ASSUMPTION)."""

    p: float = 150.0             # N m/rad
    i: float = 50.0              # N m/(rad s)
    d: float = 6.0               # N m s/rad, on the velocity error (with feed-forward)
    i_clamp: float = 3.0         # N m, bound of the integral term
    peak_torque: float = 6.0     # N m at the output, what the amplifier can give
    holding_torque: float = 0.5  # N m at the output: gearbox friction holds a disabled
                                 #   motor against loads below it (ASSUMPTION; 0 = free)


class DriveModel:
    """The state machine, modes and safety reactions of one drive."""

    def __init__(self, node_id: int, scaling: AxisScaling,
                 gains: PositionLoopGains = PositionLoopGains()):
        self.node_id = node_id
        self.scaling = scaling                 # counts <-> plant rad, per mille <-> N m
        self.gains = gains
        self.state = S.SWITCH_ON_DISABLED      # after initialisation (transition 1)
        self.mode = 0                          # 0x6061, active mode
        # parameters the master writes (drive units)
        self.max_torque = 1000                 # 0x6072 [per mille]
        self.limit_min, self.limit_max = -(1 << 31), (1 << 31) - 1     # 0x607D
        self.following_window = 0xFFFFFFFF     # 0x6065 [counts]
        self.following_timeout = 0             # 0x6066 [ms]
        self.quick_stop_option = ds.QUICK_STOP_THEN_DISABLE            # 0x605A
        self.quick_stop_deceleration = 0x7FFFFFFF                       # 0x6085 [counts/s^2]
        self.fault_reaction = ds.FAULT_REACTION_DISABLE                 # 0x605E
        self.abort_option = ds.ABORT_FAULT     # 0x6007
        self.consumer_node = 0                 # 0x1016:01 node id, time [ms]
        self.consumer_time_ms = 0
        self.cycle_period = 0.0                # 0x1006 [s]; 0 = measure SYNC intervals
        # process data (latched RPDO values are applied at SYNC)
        self.controlword = 0
        self.target_position = 0               # counts
        self.target_torque = 0                 # per mille
        self._latched = {}
        self.error_code = 0                    # 0x603F
        self.emcy = []                         # outbox: (code, error register, data)
        self.rejected = []                     # (what, detail) of refused inputs
        self.internal_limit = False
        self.following_error = False
        self.fault_time = None
        self._heartbeat_seen = None            # time of the last host heartbeat, or None
        self._comm_lost = False
        self._reset_control(0.0, 0.0, 0.0)
        self._last_sync = None
        self._held_at = None
        self._fault_stop = False
        self.torque = 0.0                      # output torque of the last control step [N m]

    # --- inputs --------------------------------------------------------------

    def latch(self, name: str, value: int):
        """An RPDO value (by pdo.Entry name), applied at the next SYNC."""
        self._latched[name] = value

    def apply(self, name: str, value: int, t: float):
        """Apply a process value now (SDO write, or an asynchronous RPDO)."""
        if name == 'controlword':
            self._on_controlword(value, t)
        elif name == 'target_position':
            self.target_position = value
        elif name == 'target_torque':
            self.target_torque = value
        elif name == 'mode':
            self.set_mode(value, t)

    def set_mode(self, mode: int, t: float) -> bool:
        if mode not in (ds.MODE_CSP, ds.MODE_CST):
            self._reject('mode', f'mode {mode} not supported (8 CSP, 10 CST)')
            return False
        if mode != self.mode:
            self.mode = mode
            self._reset_control(t, self._x, self._v)     # the new mode starts where it is
        return True

    def sync(self, t: float):
        """SYNC at t [s]: apply the latched RPDO values (after the TPDOs were sampled)."""
        if self._last_sync is not None and self.cycle_period <= 0.0:
            self._period = min(max(t - self._last_sync, 1e-4), 0.1)
        elif self.cycle_period > 0.0:
            self._period = self.cycle_period
        self._last_sync = t
        latched, self._latched = self._latched, {}
        if 'mode' in latched:
            self.set_mode(latched.pop('mode'), t)
        for name, value in latched.items():
            self.apply(name, value, t)
        # a new CSP segment: from where the reference is now to the new target
        self._segment_start = self._reference(t)[0]
        self._segment_t0 = t
        self._segment_end = self._clamp_target(self.target_position / self.scaling.counts_per_rad)

    def host_heartbeat(self, node_id: int, t: float):
        if node_id == self.consumer_node:
            self._heartbeat_seen = t
            self._comm_lost = False

    def fault(self, code: int, t: float):
        """Enter fault reaction with ``code`` (0x603F), EMCY."""
        if ds.is_faulted(self.state):
            return
        stopping = self.state in (S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE) and \
            self.fault_reaction == ds.FAULT_REACTION_QUICK_STOP
        self.state = S.FAULT_REACTION_ACTIVE
        self._fault_stop = stopping
        if stopping:
            self._start_stop(t)
        self.error_code = code
        self.fault_time = t
        self.emcy.append((code, 0x01, b'\x00' * 5))

    # --- outputs ---------------------------------------------------------------

    def statusword(self) -> int:
        target_reached = self.state is S.OPERATION_ENABLED and self.mode == ds.MODE_CSP and \
            abs(self._x - self._segment_end) * self.scaling.counts_per_rad < 10
        return ds.encode_statusword(self.state, target_reached=target_reached,
                                    internal_limit=self.internal_limit,
                                    following_error=self.following_error,
                                    warning=self._comm_lost)

    def position_counts(self, theta: float) -> int:
        return self.scaling.counts(theta)

    def torque_permille(self) -> int:
        return self.scaling.permille(self.torque)

    # --- the control step ---------------------------------------------------------

    def check(self, t: float):
        """Supervision at wall time t [s] (the runtime calls it every millisecond):
        heartbeat consumer, fault reaction completion."""
        if self.consumer_time_ms and self._heartbeat_seen is not None and not self._comm_lost \
                and t - self._heartbeat_seen > self.consumer_time_ms * 1e-3:
            self._comm_lost = True
            self.emcy.append((ds.EMCY_HEARTBEAT, 0x11, bytes([self.consumer_node, 0, 0, 0, 0])))
            self._on_comm_loss(t)
        if self.state is S.FAULT_REACTION_ACTIVE and not self._fault_stop:
            self.state = S.FAULT      # fault reaction 0x605E = 0: disable the drive function

    def control(self, t: float, dt: float, theta: float, omega: float) -> float:
        """The torque [N m, plant frame] on the motor over the next dt [s] for motor state
        theta, omega: the drive's output, or the gearbox friction while disabled."""
        d = self.scaling.direction
        cpr = self.scaling.counts_per_rad
        x, v = self.scaling.zero_counts / cpr + d * theta, d * omega    # drive frame: counts / cpr
        self._x, self._v = x, v
        tau = 0.0
        self.internal_limit = False
        if self.state is S.OPERATION_ENABLED:
            if self.mode == ds.MODE_CSP:
                ref, ref_v = self._reference(t)
                tau = self._position_loop(ref, ref_v, x, v, dt)
                self._watch_following(ref, x, t)
                self.internal_limit = self._target_clamped
            elif self.mode == ds.MODE_CST:
                tau = self.target_torque * self.scaling.torque_per_permille
                lo, hi = self._limits_rad()
                if (x >= hi and tau > 0.0) or (x <= lo and tau < 0.0):
                    tau = 0.0
                    self.internal_limit = True
        elif self.state is S.QUICK_STOP_ACTIVE or (self.state is S.FAULT_REACTION_ACTIVE
                                                   and self._fault_stop):
            ref, ref_v, stopped = self._stop_reference(t)
            tau = self._position_loop(ref, ref_v, x, v, dt)
            if stopped and self.state is S.FAULT_REACTION_ACTIVE:
                self.state = S.FAULT               # 0x605E = 2: stopped on the ramp, disable
            elif stopped and self.quick_stop_option not in ds.QUICK_STOP_HOLD_CODES:
                self.state = S.SWITCH_ON_DISABLED
        friction = 0.0
        if self.state not in (S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE) and not (
                self.state is S.FAULT_REACTION_ACTIVE and self._fault_stop):
            tau, friction = 0.0, self._friction(x, v)
        else:
            self._held_at = None
        limit = min(self.max_torque * self.scaling.torque_per_permille, self.gains.peak_torque)
        tau = min(max(tau, -limit), limit)
        self.torque = d * tau                  # what the drive reports (0x6077)
        return d * (tau + friction)

    # --- internals ---------------------------------------------------------------

    def _reject(self, what, detail):
        self.rejected.append((what, detail))
        self.emcy.append((ds.EMCY_COMMAND_REJECTED, 0x00, b'\x00' * 5))

    def _on_controlword(self, word: int, t: float):
        command = ds.decode_controlword(word, self.controlword)
        self.controlword = word
        step = ds.transition(self.state, command, self.quick_stop_option)
        if step is None:
            self._reject('controlword', f'{command.value} ({word:#06x}) not allowed in '
                         f'{self.state.value}')
            return
        new, number = step
        if new is self.state:
            return
        if number == 15:                            # fault reset
            self.error_code = 0
            self.emcy.append((ds.EMCY_NO_ERROR, 0x00, b'\x00' * 5))
        if new is S.OPERATION_ENABLED:              # enable: start from where the motor is
            self._reset_control(t, self._x, 0.0)
        if new is S.QUICK_STOP_ACTIVE:
            self._start_stop(t)
        self.state = new

    def _on_comm_loss(self, t: float):
        option = self.abort_option
        if option == ds.ABORT_FAULT:
            self.fault(ds.EMCY_HEARTBEAT, t)
        elif option == ds.ABORT_DISABLE_VOLTAGE and not ds.is_faulted(self.state):
            self.state = S.SWITCH_ON_DISABLED
        elif option == ds.ABORT_QUICK_STOP:
            if self.state is S.OPERATION_ENABLED:
                self._start_stop(t)
                self.state = S.QUICK_STOP_ACTIVE
            elif self.state in (S.READY_TO_SWITCH_ON, S.SWITCHED_ON):
                self.state = S.SWITCH_ON_DISABLED

    def _reset_control(self, t, x, v):
        self._x, self._v = x, v
        self._integral = 0.0
        self._segment_start = self._segment_end = x
        self._segment_t0 = t
        self._period = self.cycle_period or 2e-3
        self._following_since = None
        self.following_error = False
        self._target_clamped = False

    def _limits_rad(self):
        cpr = self.scaling.counts_per_rad
        return self.limit_min / cpr, self.limit_max / cpr

    def _clamp_target(self, x):
        lo, hi = self._limits_rad()
        self._target_clamped = x < lo or x > hi
        return min(max(x, lo), hi)

    def _reference(self, t):
        """CSP: linear interpolation from the last reference to the latest target."""
        span = self._segment_end - self._segment_start
        s = (t - self._segment_t0) / self._period if self._period > 0 else 1.0
        if s >= 1.0:
            return self._segment_end, 0.0
        return self._segment_start + span * max(s, 0.0), span / self._period

    def _start_stop(self, t):
        self._stop_x0, self._stop_v0, self._stop_t0 = self._x, self._v, t
        self._integral = 0.0

    def _stop_reference(self, t):
        """Position and velocity of a stop from (x0, v0) at the quick stop deceleration."""
        a = max(self.quick_stop_deceleration / self.scaling.counts_per_rad, 1e-6)
        v0, tau = self._stop_v0, t - self._stop_t0
        t_stop = abs(v0) / a
        s = math.copysign(1.0, v0) if v0 else 0.0
        if tau >= t_stop:
            return self._stop_x0 + s * v0 * v0 / (2 * a), 0.0, True
        return self._stop_x0 + v0 * tau - s * 0.5 * a * tau * tau, v0 - s * a * tau, False

    def _friction(self, x, v):
        """A disabled motor: the gearbox's static friction (stick up to holding_torque)."""
        if self._held_at is None:
            self._held_at = x
        hold = self.gains.holding_torque
        tau = self.gains.p * (self._held_at - x) - self.gains.d * v
        if abs(tau) > hold:            # slipping: the stick point moves with the motor
            self._held_at = x
            return math.copysign(hold, tau)
        return tau

    def _position_loop(self, ref, ref_v, x, v, dt):
        g = self.gains
        error = ref - x
        self._integral = min(max(self._integral + g.i * error * dt, -g.i_clamp), g.i_clamp)
        return g.p * error + self._integral + g.d * (ref_v - v)

    def _watch_following(self, ref, x, t):
        window = self.following_window / self.scaling.counts_per_rad
        if abs(ref - x) <= window:
            self._following_since = None
            self.following_error = False
            return
        self.following_error = True
        if self._following_since is None:
            self._following_since = t
        if t - self._following_since >= self.following_timeout * 1e-3:
            self.fault(ds.EMCY_FOLLOWING_ERROR, t)
