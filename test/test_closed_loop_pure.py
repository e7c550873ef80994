"""Pins the pure control loop without ROS: Decoupler -> 4 x Pid -> plant (RK4, 1 kHz).

With the default gains, gravity feed-forward and damping injection, the arm
reaches (q_d, K_d) on both joints: |q - q_d| <= 0.01 rad and the plant's
actual stiffness within 2 % of K_d; without damping injection the arm rings
(the passive joint damping ratio is ~0.04), which is why it exists.
"""

import numpy as np
import pytest

from vsa_arm_control.decoupler import Decoupler, DecouplerConfig
from vsa_arm_control.model import ArmParams
from vsa_arm_control.pid import Gains, Pid
from vsa_arm_sim.integrator import Simulation
from vsa_arm_sim.plant import ArmPlant

P = ArmParams()
DT = 1e-3


def run(q_d, k_d, seconds, config=DecouplerConfig()):
    """Closed loop from rest (hanging, motors at 0); returns q, K histories."""
    plant = ArmPlant(P)
    sim = Simulation(plant, DT, 1)
    core = Decoupler(P, config)
    pids = [Pid(Gains()) for _ in range(4)]
    x = sim.x
    core.reset(x[:2], [P.stiffness_min] * 2)
    qs, ks = [], []
    out = None
    for n in range(int(seconds / DT)):
        if n % 2 == 0:                       # decoupler at 500 Hz, PIDs at 1 kHz
            out = core.update(2 * DT, q_d, k_d, x[:2], x[2:4])
        u = [pids[i].update(out.theta[i], x[4 + i], DT, setpoint_velocity=out.theta_rate[i],
                            measured_velocity=x[8 + i]) for i in range(4)]
        x = sim.step(u + [0.0, 0.0])
        qs.append(x[:2])
        ks.append(plant.outputs(x).stiffness)
    return np.array(qs), np.array(ks)


@pytest.mark.parametrize('q_d,k_d', [((0.6, 0.3), (6.0, 4.0)), ((1.0, -0.4), (8.0, 3.0)),
                                     ((-0.5, 0.8), (4.0, 6.0))])
def test_reaches_position_and_stiffness(q_d, k_d):
    qs, ks = run(q_d, k_d, 4.0)
    np.testing.assert_allclose(qs[-1], q_d, atol=0.01)
    np.testing.assert_allclose(ks[-1], k_d, rtol=0.02)
    # and stays there over the last second
    assert np.max(np.abs(qs[-1000:] - np.array(q_d))) <= 0.01


def test_without_damping_injection_the_arm_rings():
    qs, _ = run((0.6, 0.3), (6.0, 4.0), 4.0, DecouplerConfig(damping_ratio=0.0))
    assert np.max(np.abs(qs[-1000:, 0] - 0.6)) > 0.05
