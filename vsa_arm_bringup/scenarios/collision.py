"""collision (paper section IV.C, fig. 14): the tip driven down onto a stiff sensor.

The shoulder starts at 30 or 60 deg with the forearm vertical (elbow
setpoint -q1: q1 + q2 = 0, elbow K 10 N m/rad, the stiffest, so it stays
vertical), at K_d 4 or 8 N m/rad (the paper's 400, 800 N cm/rad). A stiff
sensor (joint_sim's floor contact: 1e6 N/m, Hunt-Crossley damping
5e6 N s/m^2, so an impact lasts ~6 ms as in the paper; 4 RK4 sub-steps per
1 ms step resolve it) lies under the tip at the height the tip reaches at
q1 = 20 deg. At t = 0 the shoulder is commanded to -20 deg (the forearm kept
vertical), i.e. through the sensor, with the suite's default reference
limits (the decoupler lowers the acceleration of a softer joint, so the
softer arm arrives slower).

Metrics: peak_contact_force [N] (the first impact's peak), contact_duration
[s] (the first contact), contact_time [s] (when it starts), impact_speed
[m/s] (the tip's downward speed just before it), max_contact_force [N]
(the whole run: after the impact the frictionless tip slides on the
sensor and may strike again), stiffness_used (the decoupler's K at the
impact).
"""

import math

import numpy as np

from vsa_arm_control.model import ArmParams
from vsa_arm_sim import experiments as ex
from vsa_arm_sim.plant_params import ContactParams

from .definition import CONTACT_LEAD, PAPER_DECOUPLER, STEP, Command, Run, tip_position

NAME = 'collision'
FIGURE = 'fig. 14'
TITLE = 'Tip force of a collision with a stiff sensor'
PAPER = (
    'Rig: shoulder stiffness 400 and 800 N cm/rad, the elbow keeps the lower arm '
    'perpendicular to the ground, the tip moves down rapidly onto a six-axis force '
    'sensor (ATI, 7000 Hz); initial positions 30 and 60 deg.',
    'The higher the initial position, the greater the contact force; the contact '
    'lasts about 0.006 s; the joint at low stiffness reduces the impact force.',
)
STIFFNESS = (4.0, 8.0)
STARTS = (math.radians(30.0), math.radians(60.0))
CONTACT_ANGLE = math.radians(20.0)     # the sensor is at the tip's height here
TARGET = math.radians(-20.0)           # commanded through the sensor
ELBOW_STIFFNESS = 10.0
SENSOR_STIFFNESS = 1.0e6               # N/m
SENSOR_DAMPING = 5.0e6                 # N s/m^2
SUBSTEPS = round(STEP / 0.25e-3)      # RK4 sub-steps of 0.25 ms: the stiff sensor contact
DURATION = 1.5
# Metrics vsa_arm scenario prints per run.
HEADLINE = (
    'peak_contact_force', 'contact_duration', 'impact_speed', 'stiffness_used')
CSV_RATE = 1000.0


def sensor(params=ArmParams()):
    """The sensor's ContactParams: a floor at the tip height for q1 = CONTACT_ANGLE."""
    height = float(tip_position(params, [(CONTACT_ANGLE, -CONTACT_ANGLE)])[0, 1])
    return ContactParams(True, height, SENSOR_STIFFNESS, SENSOR_DAMPING)


def runs(quick=False, stiffness=STIFFNESS, starts=STARTS, decoupler=None, duration=DURATION):
    """One run per (start, K_d); quick: 30 deg at K 4 and 8 for 0.8 s."""
    if quick:
        starts, duration = STARTS[:1], 0.8
    contact = sensor()
    return [Run(label=f'start {math.degrees(q0):.0f} deg K={k:g}',
                inputs={'stiffness': k, 'start_angle': q0, 'target': TARGET,
                        'sensor_height': contact.height},
                start=(q0, -q0), stiffness=(k, ELBOW_STIFFNESS), duration=duration,
                commands=(Command(-CONTACT_LEAD, contact=contact),
                          Command(0.0, setpoint=(TARGET, -TARGET))),
                substeps=SUBSTEPS, decoupler={**PAPER_DECOUPLER, **(decoupler or {})})
            for q0 in starts for k in stiffness]


def metrics(run, trace):
    params = ArmParams()
    force = trace.contact_force
    hit = ex.first_contact(trace.t, force)
    out = {'max_contact_force': float(np.max(force)),
           'stiffness_used': float(trace.stiffness_used[0, 0])}
    if hit is None:
        return {**out, 'peak_contact_force': 0.0, 'contact_duration': 0.0,
                'contact_time': None, 'impact_speed': 0.0}
    start, end, peak = hit
    i = int(np.searchsorted(trace.t, start)) - 1
    q1, q2 = trace.q[i]
    w1, w2 = trace.dq[i]
    l1, l2 = params.upper_arm.length, params.forearm.length
    vy = (l1 * math.sin(q1) + l2 * math.sin(q1 + q2)) * w1 + l2 * math.sin(q1 + q2) * w2
    out.update(peak_contact_force=peak, contact_duration=end - start, contact_time=start,
               impact_speed=float(-vy), stiffness_used=float(trace.stiffness_used[i, 0]))
    return out
