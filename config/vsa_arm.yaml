# vsa_arm parameters. A ROS 2 params file:
#   ros2 run vsa_arm decoupler --ros-args -r __ns:=/vsa_arm --params-file config/vsa_arm.yaml
# and the model source for offline use (vsa_arm_control.config).
# SI units throughout; floats are written as floats (ROS parameter types are strict).
# Values marked ASSUMPTION are not in the paper.

/**:
  ros__parameters:
    model:
      spring:                       # eq. 1, F = a dl^2 + b dl + c on dl >= 0
        a: 48040.0                  # N/m^2 (paper prints 4.804 "N/cm^2")
        b: 157.4                    # N/m   (paper: 1.574 N/cm)
        c: 2.571                    # N     (preload at dl = 0)
        max_tension: 2500.0         # N, actuator limit (section II.A)
      actuator:                     # the same design on both joints
        motor_pulley_radius: 0.02   # m, Rs (Table I)
        joint_pulley_radius: 0.04   # m, RJ (Table I prints both radii as "R_s")
        rotor_inertia: 6.79e-06     # kg m^2, J_m = 67.9 g cm^2 (Table I)
        gear_ratio: 96.0            # Table I; J = 96^2 J_m = 0.0626 kg m^2 at the output
        motor_damping: 0.02         # N m s/rad at the output shaft. ASSUMPTION
        motor_torque_limit: 6.0     # N m at the output shaft. ASSUMPTION: RE-35
                                    #   continuous ~0.09 N m x 96 x ~0.7 efficiency
        theta_sum_max: 3.1          # rad, max theta1 + theta2 -> K max 10.03 N m/rad
      upper_arm:                    # shoulder link, Table I
        mass: 0.303                 # kg
        length: 0.3                 # m (Table I prints "0.3 mm"; section IV.B gives 0.30 m)
        com: 0.3                    # m, the paper's M = I + m L^2 puts the mass at L
        inertia: 0.005              # kg m^2 about the centre of mass
        damping: 0.04               # N m s/rad, D
      forearm:                      # ASSUMPTION: not in the paper; uniform rod
        mass: 0.2                   # kg
        length: 0.25                # m
        com: 0.125                  # m
        inertia: 0.0010416666666666667  # kg m^2, m l^2 / 12
        damping: 0.04               # N m s/rad. ASSUMPTION: same as the shoulder
      gravity: 9.81                 # m/s^2
      limits:                       # ASSUMPTION: software joint limits of the rig (shoulder, elbow);
                                    #   the simulator's end stops sit a little beyond them
        lower: [-2.0, -2.0]         # rad
        upper: [2.0, 2.0]           # rad

/vsa_arm/decoupler:
  ros__parameters:
    joints: [shoulder, elbow]
    update_rate: 500.0              # Hz, the loop rate (= joint_sim step_rate)
    update_on_setpoint: true        # also update when a joint_setpoint arrives (node_clock only)
    time_source: node_clock         # node_clock (timer) | joint_states (the plant's stamps)
    joint_states_timeout: 0.1       # s, older joint_states are reported stale on /diagnostics
    setpoint_timeout: 0.0           # s without a joint_setpoint -> hold position (0 = latch)
    gravity_compensation: true      # feed the 2-link gravity torque forward
    inertia_feedforward: true       # feed M(q) q'' + Coriolis of the reference forward
    stiffness_policy: nearest       # nearest | reject (infeasible K requests)
    damping_ratio: 0.7              # joint damping the impedance law aims for
    motor_bandwidth: 98.0           # rad/s, the motor loops' bandwidth (PID gains below)
    load_integral_time: 0.25        # s, integral time of the load estimate (0 = off)
    load_integral_limit: 3.0        # N m, clamp of the load estimate
    min_tension: 3.0                # N each tendon keeps at the commanded equilibrium
    torque_margin: 0.1              # N m of spring torque kept free for feedback
    motor_torque_reserve: 0.3       # fraction of the motor torque kept for motion
    motor_acceleration_limit: 0.0   # rad/s^2, the drives' target limit (0 = none)
    stiffness_relax_rate: 0.5       # N m/rad/s, a raised K is given back this slowly
    feedforward_filter_time: 0.02   # s, low-pass of the inertial feed-forward
    deflection_budget: 0.1          # rad, M a / K the reference acceleration may ask
    jerk_time: 0.1                  # s, jerk limit = deflection_budget K / (M jerk_time)
    trajectory:                     # reference limits per joint (shoulder, elbow)
      max_velocity: [2.0, 3.0]                 # rad/s
      max_acceleration: [10.0, 20.0]           # rad/s^2
      max_jerk: [80.0, 300.0]                  # rad/s^3
      max_stiffness_rate: [10.0, 10.0]         # N m/rad/s
      max_stiffness_acceleration: [60.0, 60.0] # N m/rad/s^2
      max_stiffness_jerk: [600.0, 600.0]       # N m/rad/s^3
    shoulder:
      stiffness: 5.0                # N m/rad
    elbow:
      stiffness: 5.0                # N m/rad
    collision:                      # collision reflex on the external torque estimate (docs/faults.md)
      reaction: soften              # soften | retract | hold | halt | none (report only)
      retract_distance: 0.1         # rad, retract: how far a pushed joint backs off
      threshold: [2.5, 2.0]         # N m (shoulder, elbow); above an unmodelled 0.5 kg tip load
      debounce: 0.004               # s above the threshold before it counts
      release_time: 0.5             # s below half the threshold -> re-armed (0: decoupler/rearm only)
      observer_gain: 100.0          # 1/s, momentum observer: time constant 10 ms

/vsa_arm/estimator:
  ros__parameters:
    update_rate: 250.0              # Hz
    time_source: node_clock         # node_clock (timer) | joint_states (the plant's stamps)
    external_torque:
      source: tensions              # tensions | joint_states (tau_E for the momentum observer)
      gain: 50.0                    # 1/s, momentum observer: time constant 20 ms

/vsa_arm/shoulder_m1_pid:
  ros__parameters:
    motor: shoulder_m1
    motor_state_timeout: 0.1        # s without motor_states -> stop commanding (plant disables)
    motor_setpoint_timeout: 1.0     # s without motor_setpoint -> hold it, theta_dot_d = 0
    time_source: node_clock         # node_clock | motor_states (the plant's stamps: lockstep)
    first_sample_dt: 0.002          # s, dt of the first sample after a (re)start (1 / step_rate)
    gains:                          # motor loop ~98 rad/s, zeta 1.3 (decoupler motor_bandwidth)
      p: 600.0                      # N m/rad
      i: 800.0                      # N m/(rad s), trims model error (feed-forward does the load)
      d: 16.0                       # N m s/rad on the measured velocity
      i_clamp_max: 2.0              # N m, integral term bounds
      i_clamp_min: -2.0
      u_clamp_max: 6.0              # N m, = actuator.motor_torque_limit
      u_clamp_min: -6.0
      antiwindup_strategy: conditional_integration   # none | back_calculation | conditional_integration
      tracking_time_constant: 0.0   # s, back_calculation only; 0 = sqrt(d/i)
      derivative_filter_tau: 0.002  # s, only when motor_states has no velocity
      velocity_feedforward: 16.0    # N m s/rad on theta_dot_d (= d: D acts on the velocity error)
      proportional_error_limit: 0.05  # rad, P-term error clamp: large errors close at ~1.9 rad/s

/vsa_arm/shoulder_m2_pid:
  ros__parameters:
    motor: shoulder_m2
    motor_state_timeout: 0.1        # s without motor_states -> stop commanding (plant disables)
    motor_setpoint_timeout: 1.0     # s without motor_setpoint -> hold it, theta_dot_d = 0
    time_source: node_clock         # node_clock | motor_states (the plant's stamps: lockstep)
    first_sample_dt: 0.002          # s, dt of the first sample after a (re)start (1 / step_rate)
    gains:                          # motor loop ~98 rad/s, zeta 1.3 (decoupler motor_bandwidth)
      p: 600.0                      # N m/rad
      i: 800.0                      # N m/(rad s), trims model error (feed-forward does the load)
      d: 16.0                       # N m s/rad on the measured velocity
      i_clamp_max: 2.0              # N m, integral term bounds
      i_clamp_min: -2.0
      u_clamp_max: 6.0              # N m, = actuator.motor_torque_limit
      u_clamp_min: -6.0
      antiwindup_strategy: conditional_integration   # none | back_calculation | conditional_integration
      tracking_time_constant: 0.0   # s, back_calculation only; 0 = sqrt(d/i)
      derivative_filter_tau: 0.002  # s, only when motor_states has no velocity
      velocity_feedforward: 16.0    # N m s/rad on theta_dot_d (= d: D acts on the velocity error)
      proportional_error_limit: 0.05  # rad, P-term error clamp: large errors close at ~1.9 rad/s

/vsa_arm/elbow_m1_pid:
  ros__parameters:
    motor: elbow_m1
    motor_state_timeout: 0.1        # s without motor_states -> stop commanding (plant disables)
    motor_setpoint_timeout: 1.0     # s without motor_setpoint -> hold it, theta_dot_d = 0
    time_source: node_clock         # node_clock | motor_states (the plant's stamps: lockstep)
    first_sample_dt: 0.002          # s, dt of the first sample after a (re)start (1 / step_rate)
    gains:                          # motor loop ~98 rad/s, zeta 1.3 (decoupler motor_bandwidth)
      p: 600.0                      # N m/rad
      i: 800.0                      # N m/(rad s), trims model error (feed-forward does the load)
      d: 16.0                       # N m s/rad on the measured velocity
      i_clamp_max: 2.0              # N m, integral term bounds
      i_clamp_min: -2.0
      u_clamp_max: 6.0              # N m, = actuator.motor_torque_limit
      u_clamp_min: -6.0
      antiwindup_strategy: conditional_integration   # none | back_calculation | conditional_integration
      tracking_time_constant: 0.0   # s, back_calculation only; 0 = sqrt(d/i)
      derivative_filter_tau: 0.002  # s, only when motor_states has no velocity
      velocity_feedforward: 16.0    # N m s/rad on theta_dot_d (= d: D acts on the velocity error)
      proportional_error_limit: 0.05  # rad, P-term error clamp: large errors close at ~1.9 rad/s

/vsa_arm/elbow_m2_pid:
  ros__parameters:
    motor: elbow_m2
    motor_state_timeout: 0.1        # s without motor_states -> stop commanding (plant disables)
    motor_setpoint_timeout: 1.0     # s without motor_setpoint -> hold it, theta_dot_d = 0
    time_source: node_clock         # node_clock | motor_states (the plant's stamps: lockstep)
    first_sample_dt: 0.002          # s, dt of the first sample after a (re)start (1 / step_rate)
    gains:                          # motor loop ~98 rad/s, zeta 1.3 (decoupler motor_bandwidth)
      p: 600.0                      # N m/rad
      i: 800.0                      # N m/(rad s), trims model error (feed-forward does the load)
      d: 16.0                       # N m s/rad on the measured velocity
      i_clamp_max: 2.0              # N m, integral term bounds
      i_clamp_min: -2.0
      u_clamp_max: 6.0              # N m, = actuator.motor_torque_limit
      u_clamp_min: -6.0
      antiwindup_strategy: conditional_integration   # none | back_calculation | conditional_integration
      tracking_time_constant: 0.0   # s, back_calculation only; 0 = sqrt(d/i)
      derivative_filter_tau: 0.002  # s, only when motor_states has no velocity
      velocity_feedforward: 16.0    # N m s/rad on theta_dot_d (= d: D acts on the velocity error)
      proportional_error_limit: 0.05  # rad, P-term error clamp: large errors close at ~1.9 rad/s

/vsa_arm/joint_sim:
  ros__parameters:
    step_rate: 500.0                # Hz, simulation steps per second (each advances 1/step_rate s);
                                    #   the loop rate (vsa_arm_control.rates), the CAN bus maximum
    substeps: 2                     # RK4 sub-steps per step: h = 1 ms (8 for a stiff contact)
    motor_command_timeout: 0.25     # s of simulated time: a motor_command answering an older
                                    #   state -> zero torque (free-running only)
    lockstep: false                 # true: step once per full set of motor commands
    use_numba: false                # numba RK4 step: faster steps, ~1 s slower start
    lockstep_republish_period: 0.2  # s, lockstep: republish the unchanged state when stalled
    publish_clock: false            # publish /clock and stamp with simulated time
    initial:
      joint_positions: [0.0, 0.0]            # rad, shoulder, elbow (0 = hanging)
      motor_positions: [0.0, 0.0, 0.0, 0.0]  # rad, motors order (0 = springs at dl = 0)
    contact:
      enabled: false                # floor under the tip (paper's collision experiment)
      height: -0.5                  # m, floor y; shoulder axis at 0, hanging tip at -0.55
      stiffness: 10000.0            # N/m
      damping: 10000.0              # N s/m^2, Hunt-Crossley: damper force = c depth depth_rate
    end_stops:                      # mechanical stops at model.limits -/+ margin (ASSUMPTION values)
      margin: 0.1                   # rad beyond the software limits
      stiffness: [10000.0, 1000.0]  # N m/rad (shoulder, elbow): sqrt(k/M) dt = 0.52 / 0.67 at 1 ms
      damping: [600.0, 60.0]        # N m s/rad^2, Hunt-Crossley p (k + c p'): 30 rad/s -> 2.3 deg past
    max_motor_effort: 60.0          # N m, larger |motor_command effort| is refused (plant saturates at 6)
    max_external_torque: 50.0       # N m per joint, larger |external_torque| is refused
    max_payload: 5.0                # kg per point mass on the payload topic
