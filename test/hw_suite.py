"""The suite on simulated drives in one process (test helper): decoupler, the PIDs in effort
mode, hardware_bridge and drive_sim on a private virtual CAN bus, from vsa_arm_hw.launch_specs.

Timing thresholds are the launcher's tolerant ones stretched further for a loaded, shared
2-core CI machine (a 2 s watchdog, a 3 s heartbeat consumer, torques for states up to 50 ms
old, a 1 rad / 0.5 s following error window): a starved test process delays the decoupler's
damping loop and the drives' SYNCs by tens to hundreds of ms, which the rig's values (6 ms,
15 ms, 0.2 rad / 50 ms) would rightly trip on. These tests pin behaviour; the rig's values
are pinned in bus time by test_hw_bridge_core.py and measured by benchmarks/bench_bridge.py.
"""

from dataclasses import replace
from pathlib import Path
import time
import uuid

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from vsa_arm_control.config import find_params_file
from vsa_arm_bringup.testing import RosHarness
from vsa_arm_hw.launch_specs import hardware_suite

HARDWARE_YAML = Path(__file__).resolve().parents[1] / 'config' / 'hardware.yaml'
CI_TIMING = {'watchdog.max_missed_cycles': 1000, 'heartbeat.consumer_time': 3.0,
             'command_timeout': 1.0, 'effort_max_age_cycles': 5, 'limits.following_error': 1.0,
             'limits.following_error_timeout': 0.5}


# With the rig zeroed pretensioned (both tendons taut, K = 5 N m/rad, the decoupler's
# configured stiffness), activation starts without the stiffness ramp from slack.
PRETENSIONED = [0.73] * 4     # rad, every motor


class HardwareSuite(RosHarness):
    """``pretensioned``: the bridge zeroes and drive_sim starts its motors at PRETENSIONED
    (``bridge`` / ``drive_sim`` parameters go over everything)."""

    def __init__(self, command_mode='position', bridge=None, drive_sim=None, autostart=True,
                 specs=None, pretensioned=False):
        super().__init__(args=['--ros-args', '--params-file', str(find_params_file()),
                               '--params-file', str(HARDWARE_YAML)])
        channel = f'hw_suite_{uuid.uuid4().hex}'
        bus = {'bus.interface': 'virtual', 'bus.channel': channel}
        zeroed = {'zeroing.motor_positions': PRETENSIONED} if pretensioned else {}
        started = {'initial.motor_positions': PRETENSIONED} if pretensioned else {}
        self.suite_nodes = {}
        for spec in specs or hardware_suite(simulated_drives=True, command_mode=command_mode):
            params = dict(spec.parameters)
            if spec.name == 'hardware_bridge':
                params.update(bus, **CI_TIMING, **zeroed, **(bridge or {}))
                if not autostart:
                    params['autostart'] = 'none'
            elif spec.name == 'drive_sim':
                params.update(bus, **started, **(drive_sim or {}))
            spec = replace(spec, parameters=params)
            self.suite_nodes[spec.name] = self.add(lambda context, s=spec: s.create(context,
                                                                                    '/vsa_arm'))
        self.bridge = self.suite_nodes['hardware_bridge']
        self.drive_sim = self.suite_nodes['drive_sim']
        self.watch = self.probe(name='hw_probe')
        self.joint_states = self.watch.listen('joint_states', JointState, keep=200)
        self.truth = self.watch.listen('drive_sim/joint_states', JointState, keep=200)
        self.stiffness_msgs = self.watch.listen('joint_stiffness', Float64MultiArray, keep=200)
        self.diagnostics = self.watch.listen('/diagnostics', DiagnosticArray, keep=50)

    def lifecycle_state(self):
        return self.bridge._state_machine.current_state[1]

    def wait_active(self, timeout=30.0):
        return self.spin_until(lambda: self.lifecycle_state() == 'active', timeout)

    def send_setpoint(self, **positions):
        self.client.send_setpoint(**positions)

    def set_stiffness(self, **stiffness):
        return self.client.set_stiffness(**stiffness)

    @staticmethod
    def _q(msgs):
        return dict(zip(msgs[-1].name, msgs[-1].position)) if msgs else None

    def wait_until_at(self, target, tol=0.01, stiffness=None, k_rtol=0.03, hold=0.5,
                      timeout=25.0):
        """q of both the bridge's joint_states and the simulated truth within tol of
        target (and the measured K within k_rtol) for ``hold`` s."""
        since = [None]

        def there():
            ok = True
            for msgs in (self.joint_states, self.truth):
                q = self._q(msgs)
                ok = ok and q is not None and all(abs(q[j] - v) <= tol
                                                  for j, v in target.items())
            if ok and stiffness is not None:
                k = list(self.stiffness_msgs[-1].data) if self.stiffness_msgs else None
                ok = k is not None and all(abs(a - b) <= k_rtol * b
                                           for a, b in zip(k, stiffness))
            now = time.monotonic()
            if not ok:
                since[0] = None
                return False
            since[0] = since[0] or now
            return now - since[0] >= hold
        return bool(self.spin_until(there, timeout))

    def status(self):
        """The latest bridge diagnostics as {status name without the namespace: (level,
        message, values)}: 'hardware_bridge', 'hardware_bridge: <motor> drive'."""
        out = {}
        for msg in self.diagnostics:
            for s in msg.status:
                name = s.name.rsplit('/', 1)[-1]
                if name.startswith('hardware_bridge'):
                    out[name] = (s.level[0] if isinstance(s.level, bytes) else s.level,
                                 s.message, {kv.key: kv.value for kv in s.values})
        return out
