"""Four simulated CiA 402 drives on a CAN bus, their motors moved by the arm plant (no rclpy).

The physics is the one joint_sim runs (vsa_arm_sim.plant.ArmPlant stepped by
vsa_arm_sim.integrator.Simulation): each control period (``control_period``,
1 ms) every drive's DriveModel turns the measured motor state into a torque
and the plant advances with those torques held. The plant runs on a grid
aligned with wall time: at a SYNC each drive sends its TPDOs sampled there
and applies the RPDO data it latched, then the plant steps on to where the
next SYNC is due (timing ``sync``, see DriveSimConfig: a reply leaves at once,
as a real drive's sync TPDO does). Without
SYNCs (bus silence, a dead master) housekeeping keeps the physics running,
5 ms behind wall time, and checks the heartbeat consumers; it also produces
each drive's heartbeat.

One bus thread reads every frame the bus holds, handles them in order, then
does the housekeeping when due, so a heartbeat consumer judges only after
the heartbeats already received are read. When this process falls behind (a
starved host), a read holds several SYNCs: only the newest is answered, at
once, and the older ones are as good as lost (a real drive never sees one
late; counted in ``superseded_syncs``), so a drive that lags answers late
rather than not at all.

What each drive reads from the rig (its ``DriveWiring``): its motor encoder
(counts from the power-on count, so the bridge must zero it), the tension
sensor of its tendon on an analog input, and on the m1 drive of each joint
optionally the joint encoder (0x60E4:01).

Faults to inject: ``set_bus_silence`` (nothing in or out, like a cut cable),
``inject_fault`` (a drive fault with an error code), ``set_open_winding`` (the
motor gives no torque: with a loaded tendon the drive's following error
trips in CSP).
"""

from dataclasses import dataclass, field
import sys
import threading
import time
from typing import Optional, Tuple

from vsa_arm_control.model import ArmParams
from vsa_arm_hw import cia402 as ds
from vsa_arm_hw.bus import GatedNetwork
from vsa_arm_hw.scaling import AxisScaling, TensionScaling, counts_per_rad
from .cia402_drive import DriveModel, PositionLoopGains
from .drive_sim_bus import SimulatedDrive
from .integrator import Simulation
from .plant import ArmPlant, JOINT_OF_MOTOR, initial_state

FREE_RUN_LAG_S = 0.005        # timing wall: physics at most this far behind wall time
FREE_RUN_AFTER_S = 0.5        # timing sync: physics runs on its own after this without SYNC
HOUSEKEEPING_PERIOD_S = 0.002
SYNC_COB_ID = 0x80
TIMINGS = ('sync', 'wall')


@dataclass(frozen=True)
class DriveWiring:
    """What is connected to one simulated drive (the rig's facts, not the bridge's config)."""

    node_id: int
    encoder_lines: int = 1000                  # lines per revolution, read x4
    encoder_mount: str = 'motor'               # motor | output
    direction: int = 1                         # +1: a positive count is a positive theta
    power_on_counts: int = 0                   # the count at start (an incremental encoder)
    rated_torque: float = 0.09                 # N m at the motor (0x6076)
    gear_efficiency: float = 0.7
    tension_object: Optional[Tuple[int, int]] = (0x2200, 0)
    tension: TensionScaling = TensionScaling()
    joint_encoder_lines: int = 0               # > 0: this drive reads its joint's encoder
    joint_encoder_direction: int = 1
    joint_power_on_counts: int = 0


def default_wiring(node_ids=(1, 2, 3, 4), **overrides):
    return tuple(DriveWiring(node_id=n, **overrides) for n in node_ids)


@dataclass(frozen=True)
class DriveSimConfig:
    wiring: tuple = field(default_factory=default_wiring)      # motors order
    model: ArmParams = field(default_factory=ArmParams)
    initial_joint_positions: tuple = (0.0, 0.0)                # rad
    initial_motor_positions: tuple = (0.0, 0.0, 0.0, 0.0)      # rad
    control_period: float = 0.001                              # s, drive loops and plant
    gains: PositionLoopGains = PositionLoopGains()
    jit: Optional[bool] = None
    # sync: each SYNC advances the plant by the time since the last one, at most two
    #   SYNC periods: a master stalled by a busy machine stretches simulated time
    #   instead of meeting a plant that ran on without control (like joint_sim,
    #   which skips late ticks); only without any SYNC for FREE_RUN_AFTER_S (bus
    #   silence, a dead master) the plant runs on in wall time. wall: the plant
    #   always follows wall time, as the rig does.
    timing: str = 'sync'


class DriveSimulator:
    """Four drives + the plant on one bus; ``start()``, ``stop()``, faults, ``snapshot()``."""

    def __init__(self, config: DriveSimConfig, bus, clock=time.monotonic):
        if len(config.wiring) != 4:
            raise ValueError('drive_sim needs the wiring of 4 drives (motors order)')
        self.config = config
        self.clock = clock
        self.lock = threading.RLock()
        self.network = GatedNetwork(bus, notifier=False)    # read by our bus thread
        self.network.notify = self._locked(self.network.notify)
        self.plant = ArmPlant(config.model)
        x0 = initial_state(config.initial_joint_positions, config.initial_motor_positions)
        self.sim = Simulation(self.plant, dt=config.control_period, x0=x0, jit=config.jit)
        gear = config.model.actuator.gear_ratio
        self.drives, self.joint_axes = [], []
        for i, w in enumerate(config.wiring):
            axis = AxisScaling.from_rig(w.encoder_lines, w.encoder_mount, gear, w.direction, 0,
                                        w.rated_torque, w.gear_efficiency)
            axis = axis.zeroed(w.power_on_counts, config.initial_motor_positions[i])
            peak = min(config.gains.peak_torque, config.model.actuator.motor_torque_limit)
            model = DriveModel(w.node_id, axis, PositionLoopGains(**{
                **config.gains.__dict__, 'peak_torque': peak}))
            self.drives.append(SimulatedDrive(model, self.network, w.tension_object,
                                              round(w.rated_torque * 1000),
                                              lambda: self.physics_time, clock))
            joint = None
            if w.joint_encoder_lines:
                joint = AxisScaling(counts_per_rad(w.joint_encoder_lines, 'output', 1.0),
                                    w.joint_encoder_direction).zeroed(
                    w.joint_power_on_counts,
                    config.initial_joint_positions[JOINT_OF_MOTOR[i]])
            self.joint_axes.append(joint)
        self.network.subscribe(0x80, self._on_sync)
        self.network.subscribe(0, self._on_nmt)
        if config.timing not in TIMINGS:
            raise ValueError(f'timing must be one of {TIMINGS}, got {config.timing!r}')
        self.open_winding = [False] * 4
        self.syncs = 0
        self.superseded_syncs = 0    # SYNCs read behind a newer one: not answered
        self._t0 = 0.0
        self._last_sync = self._last_tick = None
        self._due = 0.0              # timing sync: the plant time the SYNCs so far ask for
        self._stop = threading.Event()
        self._thread = None
        self._update_inputs()

    def _locked(self, fn):
        def call(*args):
            with self.lock:
                return fn(*args)
        return call

    # --- life cycle --------------------------------------------------------------

    def start(self):
        """Connect and run the bus thread (frames in, housekeeping)."""
        if sys.getswitchinterval() > 0.001:   # a GIL hand-over within a SYNC's slack
            sys.setswitchinterval(0.0005)
        self.network.connect()
        self.boot()
        self._thread = threading.Thread(target=self._run, name='drive_sim', daemon=True)
        self._thread.start()
        return self

    def boot(self):
        """Power on (without threads: then frames go in through ``network.notify`` and
        time advances through ``tick``, for lockstep tests)."""
        self._t0 = self._last_tick = self.clock()
        with self.lock:
            for drive in self.drives:
                drive.boot()
        self._next_beat = [0.0] * 4
        return self

    def stop(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.network.disconnect()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # --- faults ------------------------------------------------------------------

    def set_bus_silence(self, silent: bool):
        """Nothing in, nothing out (the drives keep running on their own)."""
        self.network.silent = bool(silent)

    def inject_fault(self, motor: int, code: int = ds.EMCY_CURRENT):
        with self.lock:
            self.drives[motor].model.fault(code, self.clock())
            self.drives[motor].drain_emcy()

    def set_open_winding(self, motor: int, open_: bool):
        with self.lock:
            self.open_winding[motor] = bool(open_)

    # --- observation ---------------------------------------------------------------

    def snapshot(self):
        """(simulated time [s], plant state 12-tuple, plant outputs, drive states)."""
        with self.lock:
            x = self.sim.x
            return self.sim.time, x, self.plant.outputs(x), [d.model.state for d in self.drives]

    @property
    def rejected(self):
        """Every input a drive refused: (node id, kind, detail)."""
        with self.lock:
            return [(d.node_id, *r) for d in self.drives
                    for r in (d.rejected + d.model.rejected)]

    # --- the physics ----------------------------------------------------------------

    @property
    def physics_time(self):
        """The plant's time on the clock's scale [s] (behind it after stalls, timing sync)."""
        return self._t0 + self.sim.steps * self.sim.dt

    def _advance(self, t):
        """Step the plant on its grid up to wall time t [s] (at most 1 s at once)."""
        dt = self.sim.dt
        due = min(int((t - self._t0) / dt) - self.sim.steps, int(1.0 / dt))
        for _ in range(max(due, 0)):
            x = self.sim.x
            t_step = self._t0 + self.sim.steps * dt
            torques = []
            for i, drive in enumerate(self.drives):
                tau = drive.model.control(t_step, dt, x[4 + i], x[8 + i])
                torques.append(0.0 if self.open_winding[i] else tau)
            self.sim.step((*torques, 0.0, 0.0))
        if due > 0:
            self._update_inputs()

    def _update_inputs(self):
        x = self.sim.x
        out = self.plant.outputs(x)
        for i, drive in enumerate(self.drives):
            w = self.config.wiring[i]
            drive.inputs[(ds.POSITION_ACTUAL, 0)] = drive.model.position_counts(x[4 + i])
            if w.tension_object is not None:
                drive.inputs[tuple(w.tension_object)] = w.tension.raw(out.tension[i])
            if self.joint_axes[i] is not None:
                drive.inputs[(ds.ADDITIONAL_POSITION_ACTUAL, 1)] = \
                    self.joint_axes[i].counts(x[JOINT_OF_MOTOR[i]])

    # --- the bus thread ---------------------------------------------------------------

    def _run(self):
        next_tick = self.clock()
        while not self._stop.is_set():
            frames = self.network.receive(max(next_tick - self.clock(), 0.0))
            if frames:
                self.network.dispatch(self.newest_sync_only(frames))
            now = self.clock()
            if now >= next_tick:
                self.tick(now)
                next_tick = now + HOUSEKEEPING_PERIOD_S

    def newest_sync_only(self, frames):
        """``frames`` (python-can Messages, in bus order) without the SYNCs that have a
        newer SYNC behind them (counted in ``superseded_syncs``)."""
        syncs = [i for i, m in enumerate(frames)
                 if m.arbitration_id == SYNC_COB_ID and not m.is_extended_id]
        if len(syncs) < 2:
            return frames
        old = set(syncs[:-1])
        self.superseded_syncs += len(old)
        return [m for i, m in enumerate(frames) if i not in old]

    # --- bus callbacks (bus thread, under the lock) ---------------------------------------

    def _on_sync(self, cob_id, data, timestamp):
        now = self.clock()
        if not all([d.check_sync(data) for d in self.drives]):
            return
        nominal = self.drives[0].model.cycle_period or 2e-3
        # timing sync: the plant advances by the interval between the SYNCs' stamps
        # (when they were sent: what the bridge's dt is), not between their handling
        # here, which this process's scheduling would add to every sample. It has
        # mostly advanced already: after each reply it steps ahead one nominal period
        # on the targets just latched (what it would do at the next SYNC), so that a
        # reply leaves at once, as a real drive's TPDO sampled at SYNC does.
        stamp = timestamp if timestamp else now
        if self.config.timing == 'wall' or self._last_sync is None:
            self._advance(now)
            self._due = self.physics_time
        else:
            gap = min(max(stamp - self._last_sync_stamp, 0.0), 2.0 * nominal)
            self._due = max(self._due, self.physics_time - nominal) + gap
            self._advance(self._due)               # a late SYNC: the rest of its interval
        self._last_sync, self._last_sync_stamp = now, stamp
        self.syncs += 1
        t = self.physics_time
        frames = []
        for drive in self.drives:
            frames += drive.tpdo_frames(drive.inputs[(ds.POSITION_ACTUAL, 0)])
            drive.model.sync(t)
        for cob, payload in frames:
            self.network.send_message(cob, payload)
        for drive in self.drives:
            drive.drain_emcy()
        if self.config.timing == 'sync':
            self._advance(self._due + nominal)     # the next interval, before its SYNC

    def _on_nmt(self, cob_id, data, timestamp):
        if len(data) == 2:
            for drive in self.drives:
                drive.on_nmt(data[0], data[1])

    def tick(self, now):
        """Housekeeping at ``now``: physics without SYNC, heartbeat consumers, heartbeats."""
        frames = []
        with self.lock:
            if self.config.timing == 'wall':
                self._advance(now - FREE_RUN_LAG_S)
            elif self._last_sync is None or now - self._last_sync > FREE_RUN_AFTER_S:
                self._advance(self.physics_time + min(now - self._last_tick, 0.1))
            self._last_tick = now
            for i, drive in enumerate(self.drives):
                drive.model.check(now)
                drive.drain_emcy()
                if drive.heartbeat_ms and now >= self._next_beat[i]:
                    self._next_beat[i] = now + drive.heartbeat_ms * 1e-3
                    frames.append(drive.heartbeat_frame())
        for cob, payload in frames:
            self.network.send_message(cob, payload)
