#!/usr/bin/env python3
"""Hardware bridge figures: four simulated drives at 500 Hz over udp_multicast.

Registered in run.py as ``bridge_udp_500hz`` (and ``bridge_echo_yardstick``):

* hardware_bridge (rig timing: 3 missed cycles, 15 ms heartbeat consumer) and
  drive_sim each in its own process, on a private UDP port;
* a passive listener in run.py's process records every frame with its kernel
  receive stamp: a cycle has "every reply" when all four TPDO1 frames come
  between its SYNC and the next one; SYNC -> last reply p50/p99 is bus time;
* CPU (fraction of one core, /proc) of the bridge and of drive_sim;
* the reactions, in bus time: drive_sim stopped (SIGSTOP: the bus goes silent
  for the bridge) -> the bridge's first quick-stop RPDO; the bridge stopped ->
  the drives' first heartbeat-loss EMCY (0x8130);
* the yardstick, the same run: a bare python-can master (4 frames + SYNC per
  cycle at 500 Hz, reading the replies) and a bare echo (4 replies per SYNC),
  on python-can's own udp_multicast bus (the bridge's skips its own frames);
  CPU also per SYNC cycle sent, which a slowed loop does not flatter.

    python benchmarks/run.py --only bridge_udp_500hz --only bridge_echo_yardstick
    python benchmarks/bench_bridge.py echo PORT | master PORT RATE SECONDS  (helpers)
"""

import os
import signal
import struct
import sys
import threading
import time

GROUP = '239.74.163.7'
SYNC, TPDO1 = 0x80, tuple(0x180 + n for n in (1, 2, 3, 4))
RPDO1 = tuple(0x200 + n for n in (1, 2, 3, 4))
EMCY = tuple(0x80 + n for n in (1, 2, 3, 4))
HEARTBEATS = tuple(0x700 + n for n in (1, 2, 3, 4))


def _port(offset):
    return 46000 + (os.getpid() * 3 + offset) % 9000


class Listener:
    """Every frame on the group with python-can's kernel receive stamp, in a thread."""

    def __init__(self, port):
        from vsa_arm_hw.bus import open_bus
        self.bus = open_bus('udp_multicast', GROUP, port=port)
        self.frames = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is not None:
                self.frames.append((msg.timestamp, msg.arbitration_id, bytes(msg.data)))

    def clear(self):
        self.frames = []

    def close(self):
        self._stop.set()
        self._thread.join(1.0)
        self.bus.shutdown()


def cycle_figures(frames):
    """% of SYNC cycles with all four TPDO1 replies, SYNC -> last reply percentiles."""
    from harness import percentile
    syncs = [t for t, cob, _ in frames if cob == SYNC]
    replies = sorted((t, cob) for t, cob, _ in frames if cob in TPDO1)
    complete, latency, k = 0, [], 0
    for i, t0 in enumerate(syncs[:-1]):
        t1 = syncs[i + 1]
        while k < len(replies) and replies[k][0] < t0:
            k += 1
        got, last, j = set(), t0, k
        while j < len(replies) and replies[j][0] < t1:
            got.add(replies[j][1])
            last = replies[j][0]
            j += 1
        if len(got) == 4:
            complete += 1
            latency.append((last - t0) * 1e6)
    n = max(len(syncs) - 1, 1)
    span = syncs[-1] - syncs[0] if len(syncs) > 1 else 0.0
    return {'cycles': len(syncs) - 1, 'complete_fraction': complete / n,
            'sync_rate_hz': (len(syncs) - 1) / span if span > 0 else 0.0,
            'sync_to_replies_p50_us': percentile(latency, 50),
            'sync_to_replies_p99_us': percentile(latency, 99),
            'sync_period_p99_error_us': percentile(
                [abs((b - a) * 1e6 - 2000.0) for a, b in zip(syncs, syncs[1:])], 99)}


def bridge_udp(ctx, rate=500):
    """hardware_bridge + drive_sim at 500 Hz over udp_multicast: replies, latency, CPU,
    reactions."""
    from harness import CpuWindow, params_files
    from vsa_arm_control.config import NAMESPACE, find_params_file
    from vsa_arm_hw.launch_specs import hardware_suite
    port = _port(1)
    bus = {'bus.interface': 'udp_multicast', 'bus.channel': GROUP, 'bus.port': port}
    specs = {s.name: s for s in hardware_suite(simulated_drives=True, tolerant_timing=False)}
    overrides = {'hardware_bridge': {**specs['hardware_bridge'].parameters, **bus,
                                     'rate': float(rate)},
                 'drive_sim': {**specs['drive_sim'].parameters, **bus}}
    files = params_files(overrides)
    files.insert(1, str(find_params_file('hardware.yaml')))
    procs = ctx.children()
    listener = Listener(port)
    try:
        procs.start('drive_sim', specs['drive_sim'].command(NAMESPACE, files))
        end = time.monotonic() + 60.0             # drives up (heartbeats) before the bridge
        while time.monotonic() < end and not any(cob in HEARTBEATS
                                                 for _t, cob, _d in listener.frames[-40:]):
            time.sleep(0.1)
        procs.check_alive()
        procs.start('hardware_bridge', specs['hardware_bridge'].command(NAMESPACE, files))
        end = time.monotonic() + 60.0
        while time.monotonic() < end and not any(cob in RPDO1 and data[:2] == b'\x0f\x00'
                                                 for _t, cob, data in listener.frames[-40:]):
            time.sleep(0.1)                       # enabled: controlword 0x000F goes out
        procs.check_alive()
        time.sleep(1.0)
        listener.clear()
        window = CpuWindow(procs.pids())
        time.sleep(ctx.duration)
        usage = window.finish()
        figures = cycle_figures(list(listener.frames))
        figures['processes'] = usage
        figures.update(_reactions(ctx, procs, listener))
    finally:
        listener.close()
        for f in files[2:]:
            os.unlink(f)
    cpu = usage['hardware_bridge']['cpu_core']
    figures['cpu_bridge_core'] = cpu
    figures['cpu_bridge_us_per_cycle'] = _per_cycle(cpu, figures)
    figures['table'] = [
        ('cycles with every reply', f'{100 * figures["complete_fraction"]:.2f} % of '
                                    f'{figures["cycles"]} ({figures["sync_rate_hz"]:.0f} Hz)'),
        ('SYNC -> all replies p50/p99', f'{figures["sync_to_replies_p50_us"]:.0f} / '
                                        f'{figures["sync_to_replies_p99_us"]:.0f} us'),
        ('SYNC period error p99', f'{figures["sync_period_p99_error_us"]:.0f} us'),
        ('CPU bridge / drive_sim', f'{cpu:.3f} / {usage["drive_sim"]["cpu_core"]:.3f} core, '
                                   f'bridge {figures["cpu_bridge_us_per_cycle"]:.0f} us/cycle'),
        ('bus silence -> bridge quick stop', _ms(figures.get('bridge_reaction_ms'))),
        ('bridge silent -> drives EMCY 0x8130', _ms(figures.get('drive_reaction_ms'))),
    ]
    return figures


def _per_cycle(cpu_core, figures):
    """CPU [us] per SYNC cycle sent (a slowed loop costs less per second, not per cycle)."""
    rate = figures['sync_rate_hz']
    return cpu_core / rate * 1e6 if rate else float('nan')


def _ms(v):
    return '-' if v is None else f'{v:.1f} ms (bus time)'


def _recover(ctx, listener, timeout=10.0):
    """~/recover the bridge (its rig-timed watchdog may have tripped on this busy
    machine); True once it sends enable (controlword 0x000F) again."""
    from std_srvs.srv import Trigger
    ros = ctx.ros()
    client = ros.node('bench_bridge_client').create_client(
        Trigger, '/vsa_arm/hardware_bridge/recover')
    if not ros.spin_until(client.service_is_ready, timeout):
        return False
    future = client.call_async(Trigger.Request())
    ros.spin_until(future.done, timeout)
    listener.clear()
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if any(cob in RPDO1 and data[:2] == b'\x0f\x00' for _t, cob, data in listener.frames[-20:]):
            return True
        time.sleep(0.01)
    return False


def _enabled_before(frames, t):
    """The bridge was sending enable (not quick stop) just before time t."""
    words = [data[:2] for ts, cob, data in frames if cob in RPDO1 and ts <= t][-4:]
    return bool(words) and all(w == b'\x0f\x00' for w in words)


def _reactions(ctx, procs, listener):
    """Stop drive_sim, then the bridge (SIGSTOP), and time the other side's reaction on
    the wire (kernel stamps): the bridge's first quick-stop RPDO after the last reply,
    the drives' first heartbeat-loss EMCY after the bridge's last frame."""
    out = {}
    sim, bridge = procs.procs['drive_sim'], procs.procs['hardware_bridge']
    if _recover(ctx, listener):
        os.kill(sim.pid, signal.SIGSTOP)
        time.sleep(0.3)
        frames = list(listener.frames)
        os.kill(sim.pid, signal.SIGCONT)
        last_reply = max((t for t, cob, _ in frames if cob in TPDO1), default=None)
        stops = [t for t, cob, data in frames if cob in RPDO1 and last_reply and
                 t > last_reply and data[:2] == b'\x02\x00']
        if last_reply and stops and _enabled_before(frames, last_reply):
            out['bridge_reaction_ms'] = (min(stops) - last_reply) * 1e3
    time.sleep(0.5)
    if _recover(ctx, listener):
        os.kill(bridge.pid, signal.SIGSTOP)
        time.sleep(0.3)
        frames = list(listener.frames)
        os.kill(bridge.pid, signal.SIGCONT)
        last_host = max((t for t, cob, _ in frames if cob in (SYNC, 0x77F)), default=None)
        emcy = [t for t, cob, data in frames if cob in EMCY and last_host and t > last_host
                and struct.unpack_from('<H', data)[0] == 0x8130]
        if last_host and emcy:
            out['drive_reaction_ms'] = (min(emcy) - last_host) * 1e3
    return out


def echo_yardstick(ctx, rate=500):
    """Bare python-can over udp_multicast: a master (4 frames + SYNC per cycle) and an echo
    (4 replies per SYNC), the same measurement as bridge_udp_500hz."""
    from harness import CpuWindow
    port = _port(2)
    procs = ctx.children()
    listener = Listener(port)
    try:
        procs.start('echo', [sys.executable, __file__, 'echo', str(port)])
        time.sleep(1.0)
        procs.start('master', [sys.executable, __file__, 'master', str(port), str(rate),
                               str(ctx.duration + 2.0)])
        time.sleep(1.0)
        listener.clear()
        window = CpuWindow(procs.pids())
        time.sleep(ctx.duration)
        usage = window.finish()
        figures = cycle_figures(list(listener.frames))
    finally:
        listener.close()
    figures['processes'] = usage
    figures['cpu_master_core'] = usage['master']['cpu_core']
    figures['cpu_master_us_per_cycle'] = _per_cycle(usage['master']['cpu_core'], figures)
    figures['table'] = [
        ('cycles with every reply', f'{100 * figures["complete_fraction"]:.2f} % of '
                                    f'{figures["cycles"]} ({figures["sync_rate_hz"]:.0f} Hz)'),
        ('SYNC -> all replies p50/p99', f'{figures["sync_to_replies_p50_us"]:.0f} / '
                                        f'{figures["sync_to_replies_p99_us"]:.0f} us'),
        ('SYNC period error p99', f'{figures["sync_period_p99_error_us"]:.0f} us'),
        ('CPU bare master / echo', f'{usage["master"]["cpu_core"]:.3f} / '
                                   f'{usage["echo"]["cpu_core"]:.3f} core, master '
                                   f'{figures["cpu_master_us_per_cycle"]:.0f} us/cycle')]
    return figures


# --- helper processes ----------------------------------------------------------------------

def bare_bus(port):
    """python-can's own udp_multicast bus (with the bridge's 8 MB socket buffers)."""
    import can
    from vsa_arm_hw.bus import _enlarge_buffers
    bus = can.Bus(interface='udp_multicast', channel=GROUP, port=port)
    _enlarge_buffers(bus._multicast._socket)
    return bus


def _echo(port):
    import can
    bus = bare_bus(port)
    replies = [can.Message(arbitration_id=c, data=bytes(8), is_extended_id=False) for c in TPDO1]
    signal.signal(signal.SIGINT, lambda *a: sys.exit(0))
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
    while True:
        msg = bus.recv(1.0)
        if msg is not None and msg.arbitration_id == SYNC:
            for reply in replies:
                bus.send(reply)


def _master(port, rate, seconds):
    import can
    if sys.getswitchinterval() > 0.001:
        sys.setswitchinterval(0.0005)
    bus = bare_bus(port)
    period = 1.0 / rate
    frames = [can.Message(arbitration_id=c, data=bytes(8), is_extended_id=False) for c in RPDO1]
    sync = can.Message(arbitration_id=SYNC, data=b'', is_extended_id=False)
    received = [0]

    def drain():                      # read everything (replies and our own loop-back)
        while True:
            if bus.recv(0.05) is not None:
                received[0] += 1
    threading.Thread(target=drain, daemon=True).start()
    next_t, end = time.monotonic(), time.monotonic() + seconds
    while time.monotonic() < end:
        now = time.monotonic()
        if now < next_t:
            time.sleep(next_t - now)
            continue
        for f in frames:
            bus.send(f)
        bus.send(sync)
        next_t += period


if __name__ == '__main__':
    if sys.argv[1] == 'echo':
        _echo(int(sys.argv[2]))
    elif sys.argv[1] == 'master':
        _master(int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]))
