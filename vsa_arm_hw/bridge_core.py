"""The bridge's decisions, one SYNC cycle at a time (pure: no rclpy, no bus, time as argument).

Each cycle the runner calls ``begin_cycle(now)`` and sends the frames it
returns (RPDOs, then SYNC, then the host heartbeat when due); every frame
from the bus goes to ``on_frame``, which returns a ``Measurement`` once every
drive has answered the cycle's SYNC. Commands come in through
``set_setpoint`` / ``set_effort``; lifecycle requests through ``enable``,
``halt``, ``recover``.

Safety (what it does, in order of precedence):
* trip (latched; quick stop of every drive, reported; left only by
  ``recover``): ``max_missed_cycles`` consecutive cycles without every reply
  (bus silence if no drive answered at all), a drive in fault, a drive that
  leaves operation enabled by itself (e.g. its communication-loss reaction),
  a drive that reboots (boot-up message), a drive whose mode does not follow;
* hold (automatic, ends when fresh commands arrive): a command older than
  ``command_timeout`` freezes the position target (position mode) or switches
  that drive to CSP at its actual position (effort mode); before the first
  command the drives hold too;
* limits: position targets outside [position_min, position_max] are refused
  (the last good one stays), target motion is limited to ``velocity_limit``
  and ``acceleration_limit`` (a step becomes a trapezoid);
  torques are clamped to +-``torque_limit`` (absurd ones, over 10x the limit
  or non-finite, refused); a torque command must answer one of the bridge's
  last STAMP_WINDOW states (command authority); a motor past a position limit with torque pushing
  it further is held at the limit in CSP instead. The drives get the same
  limits (0x607D, 0x6072) at configure.
Every controlword comes from cia402.command_towards: a legal step or a hold.
"""

import math

from vsa_arm_control.model import MOTORS
from vsa_arm_control.health import Input
from vsa_arm_control.rates import INPUT_LATE_S
from . import cia402 as ds
from .cia402 import Goal, State
from .estimation import RateEstimator, measure, zeroed_axes
from .drive_state import Drive, Measurement
from .params import BridgeConfig, drive_settings
from .pdo import drive_layout

ABSURD = 10.0                    # commands beyond 10 x a limit are refused, not clamped
STAMP_WINDOW = 64                # published states a motor_command may answer
MODE_REPORTS = 3                 # TPDO2 reports of a wrong mode in a row that trip


class BridgeCore:
    """Cycle logic of the hardware bridge (see the module docstring)."""

    def __init__(self, config: BridgeConfig):
        self.config = c = config
        self.axes = list(c.axes)
        self.joint_axes = list(c.joint_axes)
        divider = c.values['status_divider']
        self.layouts = [drive_layout(c.tension_object, c.joint_axes[i] is not None, divider)
                        for i in range(4)]
        self.drives = [Drive(m, n) for m, n in zip(MOTORS, c.node_ids)]
        self._expected = [lay.every_cycle for lay in self.layouts]
        self._mode_resend = divider + 2
        self._by_cob = {}
        for i, (d, lay) in enumerate(zip(self.drives, self.layouts)):
            for p in lay.transmitted:
                self._by_cob[p.cob_id(d.node_id)] = (i, p.number)
            self._by_cob[0x80 + d.node_id] = (i, 'emcy')
            self._by_cob[0x700 + d.node_id] = (i, 'heartbeat')
        self.enabled = False                 # the lifecycle wants the drives enabled
        self.configuring = False             # boot-ups expected (NMT reset at configure)
        self.booted = set()                  # drives whose boot-up came while configuring
        self.trip = None                     # latched reason, or None
        self.resetting = False
        self.cycle = 0
        self.missed = 0                      # consecutive incomplete cycles
        self.missed_total = 0
        self.sync_at = None
        self.sync_ns = 0
        self.sync_wall = 0.0                 # time.time() of the last SYNC (see on_frame)
        self.late_replies = 0
        self.stale_commands = 0              # commands answering no state of ours
        self.refused = {m: 0 for m in MOTORS}   # ... per motor
        self._stamp_cycle = {}               # stamp of a published Measurement -> its cycle
        self._last_sync_at = None
        self._reported_cycle = -1
        self.events = []                     # (level, text), drained by the runner
        self._rates = [RateEstimator(c.velocity_filter_tau) for _ in range(4)] + \
            [RateEstimator(c.joint_velocity_filter_tau) for _ in range(2)]
        self._q = [0.0, 0.0]
        self._period = c.period
        self._measured_sync_at = None        # SYNC time of the last Measurement
        self._heartbeat_due = 0.0
        self.heartbeat_period = c.values['heartbeat.period']
        self.host_cob = 0x700 + c.values['host_node_id']

    # --- configure-time -----------------------------------------------------------

    def zero(self, counts, joint_counts=None, tensions_raw=None):
        """Zero the encoders from the counts read at configure (zeroing.mode); returns theta."""
        self.axes, self.joint_axes = zeroed_axes(self.config, self.axes, counts, joint_counts,
                                                 tensions_raw)
        for d, a, n in zip(self.drives, self.axes, counts):
            d.counts = n
            d.target = a.position(n)
        return [a.position(n) for a, n in zip(self.axes, counts)]

    def drive_settings(self, i):
        """[(index, subindex, value)] written to drive i at configure (after zeroing)."""
        return drive_settings(self.config, self.axes[i])

    # --- requests -------------------------------------------------------------------

    def _event(self, level, text):
        self.events.append((level, text))

    def enable(self):
        """Enable the drives (activate); refused while a trip is latched."""
        if self.trip:
            return f'halted ({self.trip}); call ~/recover'
        faulted = [d.motor for d in self.drives if ds.is_faulted(d.state)]
        if faulted:
            return f'drives in fault: {faulted}; call ~/recover'
        self.enabled = True
        return None

    def disable(self):
        """Quick stop every drive (deactivate), without a trip."""
        self.enabled = False

    def halt(self, reason):
        """Quick stop every drive and latch ``reason`` until recover()."""
        if not self.trip:
            self.trip = reason
            self._event('error', f'quick stop: {reason}')

    def recover(self):
        """Start a recovery: fault reset where needed, clear the trip. Done when
        ``recovering`` is False again."""
        self.resetting = any(ds.is_faulted(d.state) for d in self.drives)
        self.trip = None
        self.missed = 0
        for d in self.drives:
            d.mode_mismatch = 0
        self._event('info', 'recover requested' + (': fault reset' if self.resetting else ''))

    @property
    def all_enabled(self):
        return all(d.state is State.OPERATION_ENABLED for d in self.drives)

    @property
    def all_halted(self):
        return all(ds.is_halted(d.state) for d in self.drives)

    # --- commands -------------------------------------------------------------------

    def set_setpoint(self, now, values: dict):
        """Position setpoints {motor: theta [rad]}; returns a refusal reason or None."""
        if not values:
            return 'motor_setpoint name: no motor named: refused'
        lo, hi = self.config.position_limits
        bad = {m: v for m, v in values.items() if not (math.isfinite(v) and lo <= v <= hi)}
        if bad:
            return f'motor_setpoint position {bad} outside [{lo}, {hi}] rad: refused'
        for d in self.drives:
            if d.motor in values:
                d.setpoint, d.setpoint_at = float(values[d.motor]), now
        return None

    def set_effort(self, now, values: dict, stamp_ns: int = None):
        """Torque commands {motor: tau [N m]}; returns a refusal reason or None.

        ``stamp_ns``: the motor_states stamp the command answers (motor_pid stamps it
        so). Command authority: a command answering none of the last STAMP_WINDOW
        states this bridge published (an unstamped or foreign writer's) is refused,
        counted per motor in ``refused``; once the last command answers a state more
        than ``effort_max_age_cycles`` cycles old, the drive holds position (CSP)
        instead of applying a torque computed from stale state.
        """
        if not values:
            return 'motor_command name: no motor named: refused'
        limit = self.config.torque_limit
        bad = {m: v for m, v in values.items() if not (math.isfinite(v) and
                                                       abs(v) <= ABSURD * limit)}
        if bad:
            return f'motor_command effort {bad} not within +-{ABSURD * limit} N m: refused'
        answered = self.cycle
        if stamp_ns is not None:
            answered = self._stamp_cycle.get(stamp_ns)
            if answered is None:
                self.stale_commands += 1
                for m in values:
                    self.refused[m] = self.refused.get(m, 0) + 1
                return (f'motor_command for {", ".join(values)} refused: its stamp answers '
                        f'none of the last {STAMP_WINDOW} motor_states of this bridge')
            if not self.config.values['effort_max_age_cycles']:
                answered = self.cycle          # judged by command_timeout only
        for d in self.drives:
            if d.motor in values:
                d.effort, d.effort_at = min(max(float(values[d.motor]), -limit), limit), now
                d.effort_cycle = answered
        return None

    # --- the cycle ---------------------------------------------------------------------

    def begin_cycle(self, now: float, stamp_ns: int, judge: bool = True):
        """The frames of a new cycle [(cob_id, data)]: RPDOs, SYNC, heartbeat when due.
        ``judge=False``: the last cycle's replies are not judged (the runner has not
        read all that came: they may be among it); its missing ones count neither way."""
        if self.cycle and judge:
            self._check_replies()
        goal = Goal.HALTED
        if self.resetting:
            goal = Goal.RESET
            if not any(ds.is_faulted(d.state) for d in self.drives):
                self.resetting = False
                self._event('info', 'fault reset done')
        elif self.enabled and not self.trip:
            goal = Goal.ENABLED
        dt = self._period if self._last_sync_at is None else now - self._last_sync_at
        frames = []
        for i, d in enumerate(self.drives):
            frames += self._drive_frames(i, d, goal, now, dt)
        frames.append((0x80, b''))
        if now >= self._heartbeat_due:
            self._heartbeat_due = now + self.heartbeat_period
            frames.append((self.host_cob, b'\x05'))
        self._last_sync_at = self.sync_at = now
        self.sync_ns = stamp_ns
        self.sync_wall = stamp_ns * 1e-9
        self.cycle += 1
        for d in self.drives:
            d.got.clear()
        return frames

    def _drive_frames(self, i, d, goal, now, dt):
        c, axis, lay = self.config, self.axes[i], self.layouts[i]
        d.controlword = ds.command_towards(d.state, goal, d.controlword)
        actual = axis.position(d.counts)
        enabled = d.state is State.OPERATION_ENABLED and goal is Goal.ENABLED
        torque = 0.0
        if not enabled or d.target is None:
            d.target, d.holding = actual, True          # copied: enabling never jumps
            d.hold_reported = False
            d.target_rate = 0.0
            d.mode = ds.MODE_CSP
        elif c.command_mode == 'position':
            fresh = now - d.setpoint_at <= c.command_timeout
            self._note_hold(d, not fresh, 'motor_setpoint', now - d.setpoint_at)
            if fresh:   # a late cycle moves the target by at most two periods' worth
                self._shape(d, min(max(dt, 0.0), 2.0 * self._period))
            else:
                d.target_rate = 0.0
        else:
            max_age = c.values['effort_max_age_cycles']
            fresh = now - d.effort_at <= c.command_timeout and (
                not max_age or self.cycle - d.effort_cycle <= max_age)
            lo, hi = c.position_limits
            if fresh and ((actual >= hi and d.effort > 0.0) or (actual <= lo and d.effort < 0.0)):
                d.at_limit = hi if actual >= hi else lo
            elif d.at_limit is not None and (not fresh or (d.effort < 0.0) == (d.at_limit == hi)):
                d.at_limit = None        # released: the command points back inside
            if fresh and d.at_limit is None:
                d.mode, torque = ds.MODE_CST, d.effort
                d.target = actual
            elif fresh:                 # pushed past a limit: the drive holds it there
                d.mode, d.target = ds.MODE_CSP, d.at_limit
            elif not d.holding:
                d.mode, d.target = ds.MODE_CSP, actual
            self._note_hold(d, not fresh, 'motor_command', now - d.effort_at)
        frames = [(lay.rpdo1.cob_id(d.node_id),
                   lay.rpdo1.pack(d.controlword, axis.counts(d.target), axis.permille(torque)))]
        # RPDO2 on a change, and again every status period while the drive shows another mode
        if d.state is not None and (d.mode != d.mode_sent or (
                d.mode != d.mode_display and self.cycle - d.mode_sent_cycle >= self._mode_resend)):
            frames.insert(0, (lay.rpdo2.cob_id(d.node_id), lay.rpdo2.pack(d.mode)))
            d.mode_sent, d.mode_sent_cycle = d.mode, self.cycle
        return frames

    def _shape(self, d, dt):
        """Move the target towards the setpoint within limits.velocity and
        limits.acceleration, braking in time (a trapezoidal profile for steps)."""
        c = self.config
        error = d.setpoint - d.target
        v_stop = math.sqrt(2.0 * c.acceleration_limit * abs(error))
        want = math.copysign(min(c.velocity_limit, v_stop, abs(error) / dt if dt else 0.0),
                             error)
        dv = c.acceleration_limit * dt
        d.target_rate = min(max(want, d.target_rate - dv), d.target_rate + dv)
        d.target += d.target_rate * dt

    def _note_hold(self, d, hold, topic, age):
        late = not hold and age > INPUT_LATE_S
        if late != d.late:          # named before the timeout acts (its sender stalled?)
            d.late = late
            sender = 'decoupler' if topic == 'motor_setpoint' else f'{d.motor}_pid'
            self._event('warn' if late else 'info',
                        Input(f'{d.motor}: {topic}', source=sender).late_text(age)
                        if late else f'{d.motor}: {topic} on time again')
        if hold != d.holding:
            # Enabling holds silently until the first command; only a hold announced as
            # stale is announced as over.
            d.holding = hold
            if hold:
                d.hold_reported = True
                self._event('warn', f'{d.motor}: {topic} older than '
                            f'{self.config.command_timeout} s: holding position')
            elif d.hold_reported:
                d.hold_reported = False
                self._event('info', f'{d.motor}: {topic} fresh again: following it')

    def _check_replies(self):
        missing = [d.motor for d, want in zip(self.drives, self._expected)
                   if not want <= d.got]
        if not missing:
            self.missed = 0
            return
        self.missed += 1
        self.missed_total += 1
        for d, want in zip(self.drives, self._expected):
            if not want <= d.got:
                d.missed_total += 1
        if self.missed >= self.config.max_missed_cycles and not self.trip:
            silent = len(missing) == 4 and all(not d.got for d in self.drives)
            what = 'bus silence (no drive answered)' if silent else f'no replies from {missing}'
            self.halt(f'{what} for {self.missed} cycles')

    def on_frame(self, cob_id: int, data, now: float, sent_at: float = None):
        """A frame from the bus; returns the Measurement when the cycle is complete.

        ``sent_at``: the frame's wall-clock stamp where the interface stamps the
        sender's time (virtual): a TPDO sent before this cycle's SYNC answers an
        earlier one and is not counted for this cycle.
        """
        hit = self._by_cob.get(cob_id)
        if hit is None:
            return None
        i, kind = hit
        if sent_at is not None and isinstance(kind, int) and sent_at < self.sync_wall:
            self.late_replies += 1
            return None
        d = self.drives[i]
        if kind == 'emcy':
            return self._on_emcy(d, bytes(data))
        if kind == 'heartbeat':
            return self._on_heartbeat(d, bytes(data), now)
        lay = self.layouts[i]
        pdo = (lay.tpdo1, lay.tpdo2, lay.tpdo3)[kind - 1]
        try:
            values = pdo.unpack(data)
        except ValueError as exc:
            self._event('warn', f'{d.motor}: {exc}: dropped')
            return None
        if kind == 1:
            d.statusword, d.counts = values[0], values[1]
            if len(values) > 2:
                d.tension_raw = values[2]
            self._on_state(d, ds.decode_statusword(d.statusword))
        elif kind == 2:
            d.mode_display, d.torque_permille = values
            self._check_mode(d)
        else:
            d.joint_counts = values[0]
        d.got.add(kind)
        if self._reported_cycle != self.cycle and all(
                want <= x.got for x, want in zip(self.drives, self._expected)):
            self._reported_cycle = self.cycle
            return self._measure()
        return None

    def _check_mode(self, d):
        """A drive that reports another mode than the one sent MODE_REPORTS times in a
        row, each at least a status period after the request, trips."""
        settled = self.cycle - d.mode_sent_cycle > self._mode_resend
        if d.mode_display != d.mode_sent and settled and d.state is State.OPERATION_ENABLED:
            d.mode_mismatch += 1
            if d.mode_mismatch >= MODE_REPORTS and self.enabled:
                self.halt(f'{d.motor}: drive stays in mode {d.mode_display}, not {d.mode_sent}')
        else:
            d.mode_mismatch = 0

    def _on_state(self, d, state):
        if state is d.state:
            return
        was, d.state = d.state, state
        self._event('error' if ds.is_faulted(state) else 'info',
                    f'{d.motor} (node {d.node_id}): {state.value if state else "unknown state"}'
                    + (f', error code {d.error_code:#06x}' if ds.is_faulted(state) else ''))
        if ds.is_faulted(state):
            self.halt(f'{d.motor} drive fault')
        elif was is State.OPERATION_ENABLED and self.enabled and not self.trip:
            self.halt(f'{d.motor} left operation enabled by itself ({state.value})')

    def _on_emcy(self, d, data):
        if len(data) < 3:
            return None
        code = int.from_bytes(data[0:2], 'little')
        if code:
            d.error_code = code
            self._event('error', f'{d.motor} (node {d.node_id}) EMCY {code:#06x} '
                        f'{ds.emcy_text(code)}, error register {data[2]:#04x}')
        else:
            self._event('info', f'{d.motor} (node {d.node_id}) EMCY: error reset')
        return None

    def _on_heartbeat(self, d, data, now):
        if not data:
            return None
        state = data[0] & 0x7F
        if state == 0 and self.configuring:
            self.booted.add(d.motor)
        elif state == 0 and d.nmt_state is not None:
            self.halt(f'{d.motor} drive rebooted (boot-up message): configure again')
        d.nmt_state, d.heartbeat_at = state, now
        return None

    def _measure(self):
        c = self.config
        # rates over the time since the last *measured* SYNC (a cycle without every
        # reply has no Measurement: its interval belongs to the next one)
        last, self._measured_sync_at = self._measured_sync_at, self.sync_at
        dt = self._period if last is None else max(self.sync_at - last, 0.5 * self._period)
        theta, torque, q, tension, tau_e, k, observable = measure(
            c, self.axes, self.joint_axes, self.drives, self._q)
        self._q = list(q)
        rates = [r.update(v, dt) for r, v in zip(self._rates, theta + q)]
        self._stamp_cycle[self.sync_ns] = self.cycle
        if len(self._stamp_cycle) > STAMP_WINDOW:
            del self._stamp_cycle[next(iter(self._stamp_cycle))]
        return Measurement(self.sync_ns, tuple(theta), tuple(rates[:4]), tuple(torque),
                           tuple(tension), tuple(q), tuple(rates[4:]), tuple(tau_e), tuple(k),
                           tuple(observable))
