"""Fixed-step integration of the arm plant for a 1 kHz loop (pure, no rclpy).

Classical 4th-order Runge-Kutta with ``substeps`` equal sub-steps per control
step; the input u is held constant over the control step (zero-order hold, as a
digital controller applies it). Two forms, the same method:

* ``rk4_step(f, t, x, dt, substeps)``: generic, for any f(t, x) -> sequence;
* ``make_arm_stepper(plant)``: the same RK4 fused with the arm's equations
  for its 12-state layout (vsa_arm_sim.plant), equal to the generic form to
  rounding. Its one source is ``arm_rk4_kernel``: plain float locals, no
  per-stage calls or tuples, the plant's constants passed in as one tuple of
  floats (``arm_constants``), so the same function runs as plain Python or,
  when numba is installed, compiled by numba.

Speed: ``python tools/sim_speed.py`` measures both forms (README, Benchmarks);
compiled, most of a step is the call from Python (argument unboxing).

JIT (optional): ``VSA_ARM_JIT=auto`` (default) uses numba when it can be
imported, ``VSA_ARM_JIT=off`` (or 0) never does; ``make_arm_stepper(plant,
jit=...)`` overrides both. The kernel is compiled once per process for one
signature (float tuples) with ``cache=True``: the first process compiles
and writes the machine code next to this file in __pycache__ (or, where
that is read-only, to numba's per-user cache directory); later ones load
it (tools/sim_speed.py prints the time). The compile happens when the
stepper is made (node start-up), never inside a control step. Any numba
failure falls back to plain Python with a warning. Parameters are data, not
compile-time constants: a new plant (a payload dropped on the arm, contact
switched on at run time) does not recompile.
"""

import functools
from math import cos, sin
import os
import warnings

from .plant import ArmPlant, lumped_constants, initial_state

JIT_ENV = 'VSA_ARM_JIT'


def rk4_step(f, t, x, dt, substeps=1):
    """Advance x(t) by dt [s] with ``substeps`` classical RK4 steps; returns a tuple."""
    h = dt / substeps
    x = tuple(x)
    for i in range(substeps):
        ti = t + i * h
        k1 = f(ti, x)
        k2 = f(ti + 0.5 * h, tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k1)))
        k3 = f(ti + 0.5 * h, tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k2)))
        k4 = f(ti + h, tuple(xi + h * ki for xi, ki in zip(x, k3)))
        x = tuple(xi + h / 6.0 * (a + 2.0 * b + 2.0 * c + d)
                  for xi, a, b, c, d in zip(x, k1, k2, k3, k4))
    return x


def arm_constants(plant: ArmPlant) -> tuple:
    """The 30 floats ``arm_rk4_kernel`` needs, in its order (see its unpacking).

    The payload, contact and end stops are data here, not compiled code: a
    new plant (another payload, contact switched on) never recompiles.
    """
    k = lumped_constants(plant.params, plant.payload)
    inv_jm = 1.0 / k['jm']
    contact, stops = plant.contact, plant.end_stops
    return tuple(float(v) for v in (
        k['a'], k['b'], k['c'], k['rs'], k['rj'],
        k['alpha'], k['beta'], k['delta'], k['g1'], k['g2'],
        k['l1'], k['l2'], k['d1'], k['d2'],
        inv_jm, k['dm'] * inv_jm, k['rs'] * inv_jm, plant.torque_limit,
        1.0 if contact.enabled else 0.0, contact.height, contact.stiffness, contact.damping,
        *plant.stop_positions, *stops.stiffness, *stops.damping))


def arm_rk4_kernel(x, u, dt, substeps, k):
    """Classical RK4 fused with the arm's equations: the new 12-tuple state.

    x: 12-tuple state, u: 6-tuple input (4 commanded motor torques [N m],
    saturated here; 2 external joint torques [N m]), dt [s], substeps (int),
    k: ``arm_constants(plant)``. Plain Python that numba also compiles
    (nothing but floats, tuples, math.sin/cos, max).

    The equations of ``plant.accelerations`` are inlined into the four RK4
    stages (plain float locals, no calls or tuples per stage). They must stay
    identical: test_integrator pins this stepper to ``rk4_step(plant.derivatives
    ...)`` to rounding.
    """
    a, b, c, rs, rj, alpha, beta, delta, g1, g2, l1, l2, d1, d2, \
        inv_jm, dm_j, rs_j, lim, contact_on, h_c, k_c, c_c, \
        lo1, hi1, lo2, hi2, ks1, ks2, cs1, cs2 = k
    # dm_j: motor damping / J [1/s]; rs_j: Rs / J [1/(kg m)]
    m1, m2, m3, m4, e1, e2 = u
    # saturated motor torque / J  [rad/s^2]
    m1 = (lim if m1 > lim else -lim if m1 < -lim else m1) * inv_jm
    m2 = (lim if m2 > lim else -lim if m2 < -lim else m2) * inv_jm
    m3 = (lim if m3 > lim else -lim if m3 < -lim else m3) * inv_jm
    m4 = (lim if m4 > lim else -lim if m4 < -lim else m4) * inv_jm
    q1, q2, w1, w2, t1, t2, t3, t4, v1, v2, v3, v4 = x
    h = dt / substeps
    # (weight of the stage in the RK4 sum, its offset from x along the previous stage's
    # slope); the first stage is x itself
    stages = ((h / 6.0, 0.0), (h / 3.0, 0.5 * h), (h / 3.0, 0.5 * h), (h / 6.0, h))
    # the previous stage's slope (numba wants every name bound before the loop)
    W1 = W2 = A1 = A2 = V1 = V2 = V3 = V4 = B1 = B2 = B3 = B4 = 0.0
    for _ in range(substeps):
        # s* accumulate h * sum(b_i k_i)
        sq1 = sq2 = sw1 = sw2 = st1 = st2 = st3 = st4 = sv1 = sv2 = sv3 = sv4 = 0.0
        for wt, nx in stages:
            # the stage state (capitals)
            if nx:
                Q1 = q1 + nx * W1
                Q2 = q2 + nx * W2
                W1 = w1 + nx * A1
                W2 = w2 + nx * A2
                T1 = t1 + nx * V1
                T2 = t2 + nx * V2
                T3 = t3 + nx * V3
                T4 = t4 + nx * V4
                V1 = v1 + nx * B1
                V2 = v2 + nx * B2
                V3 = v3 + nx * B3
                V4 = v4 + nx * B4
            else:
                Q1, Q2, W1, W2 = q1, q2, w1, w2
                T1, T2, T3, T4, V1, V2, V3, V4 = t1, t2, t3, t4, v1, v2, v3, v4
            # --- plant.accelerations, inlined ---
            x1 = rj * Q1
            x2 = rj * Q2
            dl = rs * T1 - x1
            f1 = (a * dl + b) * dl + c if dl >= 0.0 else max(c + b * dl, 0.0)
            dl = rs * T2 + x1
            f2 = (a * dl + b) * dl + c if dl >= 0.0 else max(c + b * dl, 0.0)
            dl = rs * T3 - x2
            f3 = (a * dl + b) * dl + c if dl >= 0.0 else max(c + b * dl, 0.0)
            dl = rs * T4 + x2
            f4 = (a * dl + b) * dl + c if dl >= 0.0 else max(c + b * dl, 0.0)
            s1 = sin(Q1)
            s2 = sin(Q2)
            c2 = cos(Q2)
            s12 = sin(Q1 + Q2)
            hh = beta * s2
            r1 = rj * (f1 - f2) + e1 - d1 * W1 + hh * W2 * (W1 + W1 + W2) - g1 * s1 - g2 * s12
            r2 = rj * (f3 - f4) + e2 - d2 * W2 - hh * W1 * W1 - g2 * s12
            if Q1 < lo1:
                r1 += max((lo1 - Q1) * (ks1 - cs1 * W1), 0.0)
            elif Q1 > hi1:
                r1 -= max((Q1 - hi1) * (ks1 + cs1 * W1), 0.0)
            if Q2 < lo2:
                r2 += max((lo2 - Q2) * (ks2 - cs2 * W2), 0.0)
            elif Q2 > hi2:
                r2 -= max((Q2 - hi2) * (ks2 + cs2 * W2), 0.0)
            if contact_on:
                depth = h_c + l1 * cos(Q1) + l2 * cos(Q1 + Q2)
                if depth > 0.0:
                    jy2 = l2 * s12
                    jy1 = l1 * s1 + jy2
                    fy = depth * (k_c - c_c * (jy1 * W1 + jy2 * W2))
                    if fy > 0.0:
                        r1 += jy1 * fy
                        r2 += jy2 * fy
            bc2 = beta * c2
            m11 = alpha + bc2 + bc2
            m12 = delta + bc2
            inv_det = 1.0 / (m11 * delta - m12 * m12)
            A1 = (delta * r1 - m12 * r2) * inv_det
            A2 = (m11 * r2 - m12 * r1) * inv_det
            B1 = m1 - dm_j * V1 - rs_j * f1
            B2 = m2 - dm_j * V2 - rs_j * f2
            B3 = m3 - dm_j * V3 - rs_j * f3
            B4 = m4 - dm_j * V4 - rs_j * f4
            # --- RK4 bookkeeping ---
            sq1 += wt * W1
            sq2 += wt * W2
            sw1 += wt * A1
            sw2 += wt * A2
            st1 += wt * V1
            st2 += wt * V2
            st3 += wt * V3
            st4 += wt * V4
            sv1 += wt * B1
            sv2 += wt * B2
            sv3 += wt * B3
            sv4 += wt * B4
        q1 += sq1
        q2 += sq2
        w1 += sw1
        w2 += sw2
        t1 += st1
        t2 += st2
        t3 += st3
        t4 += st4
        v1 += sv1
        v2 += sv2
        v3 += sv3
        v4 += sv4
    return (q1, q2, w1, w2, t1, t2, t3, t4, v1, v2, v3, v4)


@functools.lru_cache(maxsize=None)
def jit_kernel():
    """``arm_rk4_kernel`` compiled by numba (cached on disk), or None without numba."""
    try:
        import numba
        from numba import types as nt
    except ImportError:
        return None
    f8 = nt.float64
    signature = nt.UniTuple(f8, 12)(nt.UniTuple(f8, 12), nt.UniTuple(f8, 6), f8, nt.int64,
                                    nt.UniTuple(f8, 30))
    try:
        try:
            return numba.njit(signature, cache=True)(arm_rk4_kernel)
        except RuntimeError:          # no writable cache location: compile in memory
            return numba.njit(signature)(arm_rk4_kernel)
    except Exception as exc:  # noqa: BLE001 - any numba failure: plain Python still works
        warnings.warn(f'numba could not compile the arm stepper ({exc!r}); using plain Python',
                      RuntimeWarning)
        return None


def jit_wanted(jit=None) -> bool:
    """Whether to try numba: the argument, else ${VSA_ARM_JIT} (auto/on/1 or off/0)."""
    if jit is not None:
        return bool(jit)
    value = os.environ.get(JIT_ENV, 'auto').strip().lower()
    if value in ('auto', 'on', '1', 'true', 'yes', ''):
        return True
    if value in ('off', '0', 'false', 'no'):
        return False
    raise ValueError(f'{JIT_ENV} must be auto, on or off, got {value!r}')


def make_arm_stepper(plant: ArmPlant, jit=None):
    """``step(x, u, dt, substeps=1) -> x``: classical RK4 fused for the arm.

    x is the 12-tuple of vsa_arm_sim.plant (q, q', theta, theta'), u the 6-tuple
    (4 commanded motor torques [N m], 2 external joint torques [N m]), held over
    dt [s]; motor torques are saturated once per call.

    ``jit``: True/False to use numba or not, None for ${VSA_ARM_JIT} (default:
    numba when installed). ``step.jit`` tells which one runs.
    """
    k = arm_constants(plant)
    kernel = jit_kernel() if jit_wanted(jit) else None
    if kernel is None:
        def step(x, u, dt, substeps=1):
            return arm_rk4_kernel(x, u, dt, substeps, k)
        step.jit = False
        return step

    def step(x, u, dt, substeps=1):
        # The compiled signature takes tuples (their numbers are converted); a
        # list or array is turned into one here (a failed dispatch is slow).
        if type(x) is not tuple:
            x = tuple(float(v) for v in x)
        if type(u) is not tuple:
            u = tuple(float(v) for v in u)
        try:
            return kernel(x, u, dt, substeps, k)
        except TypeError:   # e.g. a tuple of odd number types
            return kernel(tuple(float(v) for v in x), tuple(float(v) for v in u),
                          float(dt), int(substeps), k)
    step.jit = True
    return step


class Simulation:
    """Time, state and the fused stepper: ``sim.step(u)`` advances dt [s].

    ``contact_peak=True``: ``step`` also records ``peak_contact_force``, the largest
    floor force F_y [N] at the ends of the step's RK4 sub-steps, and ``contact_time``,
    the part of the step [s] the tip was on the floor (sub-steps ending with a force,
    times their length); both 0 without contact. A short impact is so measured at
    the sub-step rate, not once per step. The sub-steps are then taken one call
    each: the same arithmetic, the same state.
    """

    def __init__(self, plant: ArmPlant, dt: float = 1e-3, substeps: int = 1, x0=None,
                 jit=None, contact_peak=False):
        if not dt > 0.0:
            raise ValueError(f'dt must be > 0 s, got {dt}')
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f'substeps must be an integer >= 1, got {substeps}')
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.x0 = tuple(x0) if x0 is not None else initial_state()
        self._jit = jit                  # see make_arm_stepper
        self.contact_peak = bool(contact_peak)
        self.peak_contact_force = 0.0
        self.contact_time = 0.0
        self.set_plant(plant)
        self.reset()

    def set_plant(self, plant: ArmPlant):
        """Step ``plant`` from now on (state and time kept); no recompilation."""
        self.plant = plant
        self._step = make_arm_stepper(plant, self._jit)

    def set_payload(self, payload):
        """Point masses [kg] (upper-arm tip, forearm tip) from the next step on.

        The masses attach moving with their link (q' is kept), as a weight
        released onto an arm at rest.
        """
        self.set_plant(self.plant.with_payload(payload))

    def reset(self, x0=None):
        """Back to x0 (or the constructor's initial state); the step count restarts."""
        if x0 is not None:
            self.x0 = tuple(x0)
        self.x = self.x0
        self.steps = 0
        self.peak_contact_force = self.contact_time = 0.0

    @property
    def time(self) -> float:
        """Simulated time since the last reset [s] (steps * dt, no drift)."""
        return self.steps * self.dt

    def step(self, u):
        """Advance one control step with inputs u held; returns the new state."""
        if self.contact_peak and self.plant.contact.enabled:
            x, h, peak, touched, outputs = self.x, self.dt / self.substeps, 0.0, 0, \
                self.plant.outputs
            for _ in range(self.substeps):
                x = self._step(x, u, h, 1)
                force = outputs(x).contact_force[1]
                peak = max(peak, force)
                touched += force > 0.0
            self.x, self.peak_contact_force, self.contact_time = x, peak, touched * h
        else:
            self.x = self._step(self.x, u, self.dt, self.substeps)
            self.peak_contact_force = self.contact_time = 0.0
        self.steps += 1
        return self.x

    def run(self, u, steps):
        """Advance ``steps`` control steps with constant u; returns the final state."""
        x, step, dt, n = self.x, self._step, self.dt, self.substeps
        for _ in range(steps):
            x = step(x, u, dt, n)
        self.x = x
        self.steps += steps
        return x
