"""The whole control loop without ROS (pure): decoupler -> 4 PIDs -> simulated arm.

The same cores the nodes run, with the suite's timing: the plant steps at
``step_rate`` with ``substeps`` RK4 sub-steps; each PID answers every motor
state and its torque acts over the next step (as joint_sim applies the
commands that arrived since its last step); the decoupler updates at
``update_rate`` from the latest joint state, and the PIDs use its output from
the next motor state on. The defaults are the suite's (vsa_arm_control.rates,
the same values as config/vsa_arm.yaml), so "the pure loop with the default
config" runs at the rates the launched suite does.
``command_delay`` adds whole steps of delay to the motor torques (a slower
bus, a loaded machine) and ``plant_params`` gives the simulated arm other
parameters than the controllers' model, for robustness checks. With
``collision=True`` the decoupler also gets the spring torque tau_E of each
sample, as the node does from joint_states: its collision reflex
(``config.collision``) runs; off by default, so the control figures are those
of the law alone.

    arm = HeadlessArm()
    arm.set_stiffness((6.0, 4.0))
    arm.set_setpoint((0.6, 0.3))
    arm.run(2.0)                     # seconds
    arm.q, arm.stiffness             # measured joint angles [rad], actual K [N m/rad]
"""

from collections import deque

from vsa_arm_control.decoupler import Decoupler, DecouplerConfig
from vsa_arm_control.model import JOINTS, ArmParams
from vsa_arm_control.pid import Gains, Pid
from vsa_arm_control.rates import LOOP_RATE_HZ, SIM_SUBSTEPS
from .integrator import Simulation
from .plant import ArmPlant, ContactParams


class HeadlessArm:
    """Decoupler + one Pid per motor + ArmPlant, stepped in simulated time."""

    def __init__(self, params: ArmParams = None, config: DecouplerConfig = None,
                 gains: Gains = None, step_rate=LOOP_RATE_HZ, update_rate=LOOP_RATE_HZ,
                 x0=None, contact: ContactParams = None, command_delay=0, jit=None,
                 plant_params: ArmParams = None, substeps=SIM_SUBSTEPS, collision=False):
        self.params = params or ArmParams()
        self.plant = ArmPlant(plant_params or self.params, contact)
        self.sim = Simulation(self.plant, 1.0 / step_rate, substeps, x0, jit=jit)
        self.dt = 1.0 / step_rate
        self._decimation = max(int(round(step_rate / update_rate)), 1)
        self.decoupler = Decoupler(self.params, config or DecouplerConfig())
        self.pids = [Pid(gains or Gains()) for _ in range(4)]
        self.external = (0.0, 0.0)
        self.targets = None             # the decoupler output the PIDs use
        self._pending = None            # ... and the one they use from the next state
        self.status = None
        self.collision = collision
        self._torques = deque([(0.0,) * 4] * (command_delay + 1), maxlen=command_delay + 1)
        x = self.sim.x
        self.decoupler.start(self.time, x[0:2], x[4:8])

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.sim.steps * self.dt

    @property
    def x(self):
        return self.sim.x

    @property
    def q(self):
        return self.sim.x[0:2]

    @property
    def dq(self):
        return self.sim.x[2:4]

    def set_payload(self, masses):
        """Point masses [kg] at the upper-arm tip and the forearm tip, from the next step
        (the plant's inertia and gravity change; the controllers are not told)."""
        self.sim.set_payload(masses)
        self.plant = self.sim.plant

    @property
    def outputs(self):
        """The plant's outputs now (joint_torque, tension, stiffness, contact, tip)."""
        return self.plant.outputs(self.sim.x)

    @property
    def stiffness(self):
        return self.outputs.stiffness

    def set_setpoint(self, q, velocity=None):
        """Joint setpoint q_d [rad] per joint (None = keep); returns a refusal reason or None."""
        reason = self.decoupler.setpoint_rejection(
            {j: v for j, v in zip(JOINTS, q) if v is not None}, JOINTS)

        if reason is None:
            self.decoupler.set_joint_setpoint(self.time, q, velocity)
        return reason

    def set_stiffness(self, stiffness):
        self.decoupler.set_stiffness(self.time, stiffness)

    def step(self):
        """One plant step (and a decoupler update when it is due)."""
        x = self.sim.x
        if self._pending is not None:
            self.targets, self._pending = self._pending, None
        if self.sim.steps % self._decimation == 0:
            tau_e = self.plant.outputs(x).joint_torque if self.collision else None
            self._pending, self.status, _ = self.decoupler.update(self.time, x[0:2], x[2:4],
                                                                  tau_e)
            if self.targets is None:
                self.targets, self._pending = self._pending, None
        t = self.targets
        torques = tuple(
            pid.update(t.theta[i], x[4 + i], self.dt, t.theta_rate[i], x[8 + i], t.effort[i])
            for i, pid in enumerate(self.pids))
        self._torques.append(torques)
        self.sim.step(self._torques[0] + tuple(self.external))

    def run(self, seconds, record=None):
        """Step for ``seconds``; ``record(arm)`` is called after every step."""
        for _ in range(int(round(seconds / self.dt))):
            self.step()
            if record is not None:
                record(self)
