"""Pins the paper's experiments as scenarios on the pure loop (vsa_arm_bringup.scenarios).

The physics their metrics must show, on shortened runs:
* a load torque T on a joint held horizontal (gravity's slope zero there),
  load integral off: the steady deflection is T/K within 2 %, both tendons taut;
* the same mass released at 80 deg deflects the stiffer shoulder less, by
  between T/K and the undamped 2 T/K;
* bare equilibrium-point control (no load model) settles where K (q_d - q)
  = G(q) on both joints; the suite's controller at the target within 0.1 %;
* the collision: the suite's softer shoulder arrives slower and hits with less
  force, the contact lasting 5-8 ms (the paper's ~6 ms); at one reference speed
  the impact peak is the same within 3 % at both stiffnesses and grows with the
  impact speed; coasting at its speed limit (from 60 deg) it is, within 3 %, that
  of the links' effective mass at the tip alone on the sensor (a 1-DOF
  Hunt-Crossley impact): the springs keep the motors out of a ~6 ms impact;
* stiffness stages: the arm's K reaches each feasible K_d within 1 %, a K_d
  below the feasible minimum is raised to it, and both tensions match eq. 1
  at the stage's motor angles;
* sine tracking degrades at a low K_d (the reference's deflection budget),
  K 7 tracks within 0.01 rad after the start.
And the files: every scenario's quick variant writes NAME.png/.csv/.json with
a ``runs`` list of SI inputs and metrics; the registry and the CLI list them.
"""

import csv
import json
import math

import numpy as np
import pytest

from vsa_arm_bringup import cli
from vsa_arm_bringup.scenarios import get, names
from vsa_arm_bringup.scenarios import collision, impact_load, position_accuracy, \
    position_tracking, stiffness_staircase
from vsa_arm_bringup.scenarios.definition import Command, Run, sine_setpoint, stream
from vsa_arm_bringup.scenarios.headless import run_headless
from vsa_arm_bringup.scenarios.runner import run_scenario, write_outputs
from vsa_arm_control.equilibrium import half_stretch
from vsa_arm_control.model import ArmParams, gravity_torques, spring_force

PARAMS = ArmParams()


def results(module, runs):
    return run_scenario(module, runs=runs, progress=False)


def test_steady_deflection_is_load_over_stiffness_while_taut():
    k, torque = 8.0, 0.4
    run = Run('hold', {}, start=(math.pi / 2, 0.0), stiffness=(k, 5.0), duration=2.5,
              commands=(Command(0.0, external_torque=(torque, 0.0)),),
              decoupler={'load_integral_time': 0.0})
    tr = run_headless(run)
    steady = tr.window(2.0)
    deflection = np.mean(tr.q[steady, 0]) - math.pi / 2
    assert deflection == pytest.approx(torque / k, rel=0.02)
    assert np.min(tr.tension[:, :2]) > 0.0                 # taut throughout
    assert np.mean(tr.stiffness[steady, 0]) == pytest.approx(k, rel=1e-3)


def test_stiffer_shoulder_deflects_less_under_the_same_impact():
    rs = results(impact_load, impact_load.runs(stiffness=(6.0, 9.0), masses=(0.5,),
                                               duration=1.2))
    soft, stiff = (r.metrics for r in rs)
    assert stiff['max_deflection'] < soft['max_deflection']
    for r in rs:
        t_over_k = r.run.inputs['load_torque'] / r.metrics['stiffness_used']
        assert t_over_k <= r.metrics['max_deflection'] <= 2.0 * t_over_k


def test_equilibrium_point_control_settles_where_springs_hold_the_weight():
    rs = results(position_accuracy, position_accuracy.runs(
        stiffness=(4.0, 8.0), controllers=('no_load_model', 'suite')))
    for r in rs:
        k = r.metrics['stiffness_used']
        q1, q2 = np.mean(r.trace.q[r.trace.window(r.trace.t[-1] - 0.3)], axis=0)
        assert np.min(r.trace.tension[-300:]) > 0.0
        if r.run.inputs['controller'] == 'suite':
            assert r.metrics['relative_error'] < 1e-3
            continue
        g1, g2 = gravity_torques(PARAMS, q1, q2)
        assert k * (position_accuracy.TARGET - q1) == pytest.approx(g1, rel=1e-3)
        assert 5.0 * (0.0 - q2) == pytest.approx(g2, rel=1e-3)
    errors = {r.run.inputs['stiffness']: r.metrics['relative_error'] for r in rs
              if r.run.inputs['controller'] == 'no_load_model'}
    assert errors[8.0] < errors[4.0]


def test_collision_softer_arm_hits_slower_and_softer():
    rs = results(collision, collision.runs(quick=True))
    soft, stiff = (r.metrics for r in rs)
    assert soft['impact_speed'] < stiff['impact_speed']
    assert soft['peak_contact_force'] < stiff['peak_contact_force']
    for m in (soft, stiff):
        assert 0.005 <= m['contact_duration'] <= 0.008      # the paper's ~6 ms


def test_collision_at_one_speed_the_impact_is_the_links_inertia():
    same_speed = {'trajectory.max_acceleration': [5.0, 20.0],
                  'trajectory.max_jerk': [50.0, 300.0]}
    rs = results(collision, collision.runs(decoupler=same_speed, duration=0.9))
    by = {(round(math.degrees(r.run.inputs['start_angle'])), r.run.inputs['stiffness']):
          r.metrics for r in rs}
    for start in (30, 60):
        soft, stiff = by[start, 4.0], by[start, 8.0]
        assert soft['impact_speed'] == pytest.approx(stiff['impact_speed'], rel=0.02)
        assert soft['peak_contact_force'] == pytest.approx(stiff['peak_contact_force'],
                                                           rel=0.03)
    assert by[60, 8.0]['impact_speed'] > 1.2 * by[30, 8.0]['impact_speed']
    assert by[60, 8.0]['peak_contact_force'] > by[30, 8.0]['peak_contact_force']
    mass = tip_mass(collision.CONTACT_ANGLE)
    for k in (4.0, 8.0):
        m = by[60, k]
        assert m['peak_contact_force'] == pytest.approx(
            hunt_crossley_peak(mass, m['impact_speed']), rel=0.03)


def tip_mass(q1):
    """Effective mass [kg] of the links at the tip, vertically, forearm vertical (q2 = -q1),
    both joints free: 1 / (J M(q)^-1 J^T), J the tip's vertical Jacobian (elbow term 0)."""
    from vsa_arm_sim.plant_params import lumped_constants
    k = lumped_constants(PARAMS)
    c2 = math.cos(-q1)
    m11, m12, m22 = k['alpha'] + 2 * k['beta'] * c2, k['delta'] + k['beta'] * c2, k['delta']
    lever = k['l1'] * math.sin(q1)
    return (m11 * m22 - m12 ** 2) / (m22 * lever ** 2)


def hunt_crossley_peak(mass, speed, h=1e-7):
    """Peak force [N] of a mass hitting the sensor at ``speed`` (F = d (k + c d'), semi-implicit
    Euler in steps of h)."""
    depth, rate, peak = 0.0, speed, 0.0
    k, c = collision.SENSOR_STIFFNESS, collision.SENSOR_DAMPING
    while rate > 0.0 or depth > 0.0:
        force = max(depth * (k + c * rate), 0.0)
        peak = max(peak, force)
        rate -= force / mass * h
        depth += rate * h
    return peak


def test_stiffness_stages_reach_feasible_targets_with_the_tensions_of_eq_1():
    runs = stiffness_staircase.runs(stages=(1.0, 3.0, 7.0), stage=1.5, ramp=1.0, hold=0.5)
    stages = results(stiffness_staircase, runs[1:])[0].metrics['stages']
    assert stages[0]['stiffness_used'] == pytest.approx(1.7504, abs=1e-3)   # K_min hanging
    for s in stages:
        k = max(s['stiffness'], stages[0]['stiffness_used'])
        assert s['achieved_stiffness'] == pytest.approx(k, rel=0.01)
        f = spring_force(PARAMS.spring, half_stretch(PARAMS, s['achieved_stiffness']))
        assert s['tension_m1'] == pytest.approx(f, rel=0.01)
        assert s['tension_m2'] == pytest.approx(f, rel=0.01)
    tensions = [s['tension_m1'] for s in stages]
    assert tensions == sorted(tensions)


def test_sine_tracking_degrades_at_low_stiffness():
    rs = results(position_tracking, position_tracking.runs(
        stiffness=(1.0, 7.0), waveforms=('sine',), periods=1.0))
    low, high = (r.metrics for r in rs)
    assert low['rms_error'] > 3 * high['rms_error']
    assert low['lag'] > high['lag']
    assert high['rms_error_after_start'] < 0.01


def test_run_definitions_hold_their_inputs():
    run = Run('r', {}, start=(0.1, 0.0), stiffness=(4.0, 5.0), duration=1.0,
              commands=(Command(0.5, setpoint=(0.3, 0.0)), Command(0.2, stiffness=(6.0, 5.0))))
    t = np.array([0.0, 0.2, 0.49, 0.5, 0.9])
    assert run.setpoints(t)[:, 0].tolist() == [0.1, 0.1, 0.1, 0.3, 0.3]
    assert run.stiffness_requested(t)[:, 0].tolist() == [4.0, 6.0, 6.0, 6.0, 6.0]
    s = stream(0.0, 0.1, sine_setpoint(0, 1.0, 0.4), rate=100.0)
    assert len(s) == 10 and s[1].t == pytest.approx(0.01)
    assert s[5].setpoint[0] == pytest.approx(math.sin(2 * math.pi * 0.05 / 0.4))


@pytest.mark.parametrize('name', names())
def test_quick_scenario_writes_its_three_files(name, tmp_path):
    module = get(name)
    rs = run_scenario(module, quick=True, progress=False)
    paths = write_outputs(module, rs, tmp_path)
    assert {p.name for p in tmp_path.iterdir()} == {f'{name}.{e}' for e in ('png', 'csv', 'json')}
    assert paths['png'].stat().st_size > 10_000
    doc = json.loads(paths['json'].read_text())
    assert doc['scenario'] == name and doc['figure'].startswith('fig.') and doc['paper']
    assert doc['runs'] and all('label' in r and 'stiffness' in r for r in doc['runs'])
    with open(paths['csv']) as f:
        rows = list(csv.reader(f))
    assert rows[0][:3] == ['run', 'label', 't'] and len(rows) > 10
    assert {int(r[0]) for r in rows[1:]} == set(range(1, len(rs) + 1))


def test_cli_lists_the_scenarios_and_refuses_an_unknown_one(capsys):
    assert cli.main(['scenario', '--list']) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert listed == names()
    assert cli.main(['scenario', 'no_such_experiment']) == 2
    assert 'unknown scenario' in capsys.readouterr().err
