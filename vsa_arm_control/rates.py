"""The control loop's rates: one source for the node schemas, the headless loop and tests (pure).

``LOOP_RATE_HZ`` is the rate of the whole loop: joint_sim steps at it (its
``step_rate``), each motor_pid answers every motor state, and the decoupler
updates at it (its ``update_rate``). 500 Hz is what the CAN hardware carries:
four drives on one 1 Mbit/s bus cannot be cycled at 1 kHz (the design doc,
hardware), so the simulated loop runs at the rate the real one will.

``SIM_SUBSTEPS`` RK4 sub-steps per simulation step keep the integration step
at 1 ms, where the end stops' sqrt(k / M) h stays below the simulator's
guard (vsa_arm_sim.sim_core.MAX_STOP_FREQUENCY_STEPS).

``INPUT_LATE_S``: an input a node takes every cycle (a motor's command in
joint_sim, joint_states in the decoupler, motor_setpoint in a PID) that is
this old, 25 cycles, names its sender on /diagnostics and in the log
(vsa_arm_control.health.Input.late): a stalled node is named within ~70 ms,
well before the inputs' timeouts act (a motor disabled after
motor_command_timeout).

The params file (config/vsa_arm.yaml) repeats these values for the nodes;
the tests check that it does.
"""

LOOP_RATE_HZ = 500.0            # Hz
LOOP_PERIOD_S = 1.0 / LOOP_RATE_HZ
SIM_SUBSTEPS = 2                # RK4 sub-steps per simulation step (h = 1 ms)
INPUT_LATE_S = 0.05             # s: an input due every cycle this old is named late
