"""The bridge's health as plain entries for /diagnostics (pure, no rclpy).

``entries(core, stats, now, name)`` -> [(name, level, message, {key: value})] with
level 0 OK, 1 WARN, 2 ERROR (diagnostic_msgs/DiagnosticStatus levels): one for
the bridge (achieved rate and late cycles over the report window, counts since
the start, incomplete cycles, SYNC -> replies
latency, trip, stale and late commands named, command ages) and one per drive (power
state, mode, error code 0x603F / last EMCY, NMT state from its heartbeat, age
of its heartbeat, missed replies). The bridge's status is named by the node's
fully qualified name (as every node of the suite reports, so the launcher
judges it and shows its rate), each drive's ``<name>: <motor> drive``.
``HoldUps`` turns the delays of the bridge's threads into throttled warnings.
"""

import math

from vsa_arm_control.rates import INPUT_LATE_S
from . import cia402 as ds

OK, WARN, ERROR = 0, 1, 2


def _percentile(values, p):
    if not values:
        return math.nan
    s = sorted(values)
    return s[min(len(s) - 1, int(round(p / 100.0 * (len(s) - 1))))]


def entries(core, stats, now, name='hardware_bridge'):
    c = core.config
    lat = list(stats.latencies)[-1000:]
    # Stale inputs named only while the drives follow commands (WARN): a latched trip or
    # ~/halt holds them on purpose; named at its ERROR level, the launcher's stall rule
    # would stop the suite for it.
    holding = [d.motor for d in core.drives if core.enabled and not core.trip and d.holding]
    late = [d.motor for d in core.drives if core.enabled and d.late and not d.holding]
    ages = {}
    for d in core.drives:
        at = d.setpoint_at if c.command_mode == 'position' else d.effort_at
        ages[d.motor] = now - at
    topic = 'motor_setpoint' if c.command_mode == 'position' else 'motor_command'
    late_cycles = stats.window_late
    level = ERROR if core.trip else (WARN if holding or late or late_cycles else OK)
    if core.trip:
        message = f'halted: {core.trip} (call ~/recover)'
    elif not core.enabled:
        message = 'drives halted (inactive)'
    elif holding:
        message = f'stale {topic} for {holding}: holding position'
    elif late:
        message = f'{topic} late for {late}: ' + ', '.join(
            f'{m} {ages[m]:.3f} s old' for m in late)
    elif late_cycles:
        message = (f'{late_cycles} late cycle{"s" if late_cycles > 1 else ""} in the last '
                   f'{stats.window_s:.1f} s (the bridge\'s cycle thread held up)')
    else:
        message = f'{c.command_mode} mode, following commands'
    bridge = {
        'command_mode': c.command_mode,
        'rate_nominal_hz': f'{c.rate:g}',
        'rate_achieved_hz': f'{stats.window_rate:.1f}',
        'window_s': f'{stats.window_s:.3f}',     # the rate's and late_cycles_window's
        'cycles': str(stats.cycles),
        'cycles_with_every_reply': str(stats.complete),
        'late_cycles': str(stats.late),
        'late_cycles_window': str(late_cycles),
        'incomplete_cycles': str(core.missed_total),
        'sync_to_replies_p50_us': f'{_percentile(lat, 50) * 1e6:.0f}',
        'sync_to_replies_p99_us': f'{_percentile(lat, 99) * 1e6:.0f}',
        'stale_inputs': ','.join(holding),
        'late_inputs': ','.join(late),
        **{f'command_age_{m}_s': (f'{a:.3f}' if math.isfinite(a) else 'never')
           for m, a in ages.items()},
    }
    out = [(name, level, message, bridge)]
    for d in core.drives:
        faulted = ds.is_faulted(d.state)
        lvl = ERROR if faulted else (WARN if d.state is None or
                                     (core.enabled and d.state is not ds.State.OPERATION_ENABLED)
                                     else OK)
        hb_age = now - d.heartbeat_at if d.heartbeat_at is not None else math.inf
        values = {
            'node_id': str(d.node_id),
            'state': d.state.value if d.state else 'no reply',
            'statusword': f'{d.statusword:#06x}',
            'mode': ds.MODE_NAMES.get(d.mode_display, str(d.mode_display)),
            'error_code': f'{d.error_code:#06x} {ds.emcy_text(d.error_code)}',
            'nmt_state': {0: 'boot-up', 4: 'stopped', 5: 'operational',
                          127: 'pre-operational'}.get(d.nmt_state, str(d.nmt_state)),
            'heartbeat_age_s': f'{hb_age:.3f}' if math.isfinite(hb_age) else 'never',
            'missed_replies': str(d.missed_total),
        }
        text = values['state'] + (f', error {values["error_code"]}' if faulted else '')
        out.append((f'{name}: {d.motor} drive', lvl, text, values))
    return out


class HoldUps:
    """Delays of the bridge's threads of at least ``at_least`` s, named in a warning
    at most every ``every`` s per kind (the worst since the last, with their count).
    A kind is its text, with ``{:.3f}`` for the delay [s]."""

    LATE_CYCLE = 'SYNC cycle {:.3f} s late: the cycle thread was held up (busy host?)'
    RECEPTION_BEHIND = ('reception behind the bus for {:.3f} s of cycles: their replies '
                        'were not judged (busy host?)')

    def __init__(self, on_event, at_least=INPUT_LATE_S, every=1.0):
        self.on_event, self.at_least, self.every = on_event, at_least, every
        self._pending = {}              # kind -> delays [s] not yet named
        self._named_at = {}

    def note(self, kind, delay, now):
        if delay >= self.at_least:
            self._pending.setdefault(kind, []).append(delay)
            self.flush(now)

    def flush(self, now):
        for kind, delays in self._pending.items():
            if delays and now - self._named_at.get(kind, -math.inf) >= self.every:
                self._named_at[kind] = now
                self.on_event('warn', kind.format(max(delays)) + (
                    f'; {len(delays)} such delays since the last' if len(delays) > 1 else ''))
                delays.clear()
