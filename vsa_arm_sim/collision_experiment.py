"""The paper's collision experiment (fig. 14) on the headless arm, with and without the
reflex (pure).

Setup (paper section IV.C): the shoulder at K_d = 4 or 8 N m/rad (400, 800
N cm/rad) starts at 30 or 60 deg with the forearm kept vertical (q2 = -q1,
elbow K 10 N m/rad); the tip is driven down onto a stiff sensor: a floor
(plant ContactParams, 1e6 N/m, Hunt-Crossley damping 5e6 N s/m^2, so that a
strike lasts about 6 ms as in the paper; 4 RK4 sub-steps per 2 ms step) at
the height the tip has at q1 = 20 deg, the shoulder commanded to -20 deg
(through the sensor) at the suite's reference limits. The decoupler's
collision reflex (``collision.reaction``: none, soften, retract, hold,
halt) runs on the spring torque of each sample, as in the suite.

Measured from the contact force and the reflex's events: the contact time
(the first step with a force), the detection time after it, the first
strike's peak force and duration, the largest force after the first strike
(later strikes, the push), the largest force from REFLEX_REACH_S after
contact on (what a reflex can change: the first strike and the forearm's
rebound onto the sensor ~30 ms later are the links' own inertia, decided
before the springs can pass on anything the motors do), and the mean force
from 0.2 to 1.0 s after contact (the arm pressing on towards its target).
"""

from dataclasses import dataclass, replace
import math

import numpy as np

from vsa_arm_control.collision import CollisionConfig
from vsa_arm_control.decoupler import DecouplerConfig
from vsa_arm_control.model import ArmParams
from .headless import HeadlessArm
from .plant import ArmPlant, ContactParams

STIFFNESS = (4.0, 8.0)                 # N m/rad, shoulder K_d
STARTS_DEG = (30.0, 60.0)
CONTACT_DEG = 20.0                     # the sensor is at the tip's height here
TARGET_DEG = -20.0
ELBOW_STIFFNESS = 10.0
SENSOR = dict(stiffness=1.0e6, damping=5.0e6)
SUBSTEPS = 4
SETTLE_S = 3.0
DURATION_S = 1.5
# s after contact: before it the strikes are the links' own inertia (the first, and the
# forearm's rebound ~30 ms later), which no reflex reaches through the springs
REFLEX_REACH_S = 0.05


@dataclass(frozen=True)
class Impact:
    """The measurements of one run (SI; None where there was no contact / no event)."""

    stiffness: float               # N m/rad, shoulder K_d
    start_deg: float
    reaction: str
    contact_time: float            # s after the move started
    detection_delay: float         # s from contact to the collision event
    first_peak: float              # N, the first strike's peak force
    first_duration: float          # s, the first strike's length
    later_peak: float              # N, the largest force after the first strike
    reach_peak: float              # N, the largest force from REFLEX_REACH_S after contact on
    pressing: float                # N, mean force 0.2 .. 1.0 s after contact
    event_joint: str


def sensor(params=ArmParams()) -> ContactParams:
    """The floor at the tip height for q1 = CONTACT_DEG with the forearm vertical."""
    q1 = math.radians(CONTACT_DEG)
    height = -params.upper_arm.length * math.cos(q1) - params.forearm.length
    return ContactParams(True, height, SENSOR['stiffness'], SENSOR['damping'])


def run(stiffness, start_deg, reaction='soften', collision: CollisionConfig = None,
        duration=DURATION_S) -> Impact:
    """One run of the experiment (see the module doc)."""
    config = DecouplerConfig(collision=replace(collision or CollisionConfig(),
                                               reaction=reaction))
    arm = HeadlessArm(config=config, collision=True)
    q0 = math.radians(start_deg)
    arm.set_stiffness((stiffness, ELBOW_STIFFNESS))
    arm.set_setpoint((q0, -q0))
    arm.run(SETTLE_S)
    arm.sim.set_plant(ArmPlant(arm.params, sensor(arm.params)))
    arm.plant = arm.sim.plant
    arm.sim.substeps = SUBSTEPS
    arm.decoupler.collision.events.clear()
    target = math.radians(TARGET_DEG)
    t0 = arm.time
    arm.set_setpoint((target, -target))
    rows = []
    for _ in range(int(round(duration / arm.dt))):
        arm.step()
        rows.append((arm.time - t0, arm.outputs.contact_force[1]))
    t, force = np.array(rows).T
    events = [e for kind, e, *_ in arm.decoupler.collision.events if kind == 'collision']
    return _measure(stiffness, start_deg, reaction, t, force, events[0] if events else None,
                    t0)


def _measure(stiffness, start_deg, reaction, t, force, event, t0):
    touching = np.nonzero(force > 0.0)[0]
    if len(touching) == 0:
        return Impact(stiffness, start_deg, reaction, None, None, 0.0, 0.0, 0.0, 0.0, 0.0,
                      event.joint if event else None)
    i = int(touching[0])
    j = i
    while j < len(force) and force[j] > 0.0:
        j += 1
    contact = float(t[i])
    window = (t > contact + 0.2) & (t < contact + 1.0)
    reach = t >= contact + REFLEX_REACH_S
    return Impact(stiffness, start_deg, reaction, contact,
                  None if event is None else event.time - t0 - contact,
                  float(force[i:j].max()), float(t[j - 1] - t[i]),
                  float(force[j:].max()) if j < len(force) else 0.0,
                  float(force[reach].max()) if reach.any() else 0.0,
                  float(force[window].mean()) if window.any() else 0.0,
                  event.joint if event else None)


def table(reactions=('none', 'soften', 'retract', 'hold')):
    """Every (K_d, start, reaction) of the experiment: [Impact]."""
    return [run(k, s, r) for k in STIFFNESS for s in STARTS_DEG for r in reactions]
