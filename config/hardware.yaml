# vsa_arm hardware: the CANopen bridge to the rig's drives and the simulated drives.
# A ROS 2 params file, used with config/vsa_arm.yaml (the model under /** comes from there):
#   hardware_bridge --ros-args -r __ns:=/vsa_arm --params-file config/vsa_arm.yaml \
#       --params-file config/hardware.yaml
# SI units; floats written as floats, integers as integers (ROS parameter types are strict).
# Values marked ASSUMPTION are the rig's as far as the paper tells; check them on the bench
# (docs/hardware.md, "Connecting the rig").

/vsa_arm/hardware_bridge:
  ros__parameters:
    bus:
      interface: socketcan          # socketcan on the rig | udp_multicast | virtual
      channel: can0
      port: 0                       # udp_multicast only
      bitrate: 1000000              # bit/s (socketcan: set with ip link)
    host_node_id: 127               # the bridge's heartbeat COB-ID 0x77F
    shoulder_m1: {node_id: 1, direction: 1, zero_offset: 0}    # ASSUMPTION: node ids 1-4
    shoulder_m2: {node_id: 2, direction: 1, zero_offset: 0}    #   in motors order
    elbow_m1: {node_id: 3, direction: 1, zero_offset: 0}
    elbow_m2: {node_id: 4, direction: -1, zero_offset: 0}      # ASSUMPTION: wired mirrored
    shoulder: {joint_encoder_direction: 1}
    elbow: {joint_encoder_direction: 1}
    rate: 500.0                     # Hz, SYNC; <= 500 Hz for four drives on one bus
    status_divider: 10              # mode display + torque actual every 10th SYNC (50 Hz)
    command_mode: position          # position (CSP, no PIDs) | effort (CST, the PIDs run)
    command_timeout: 0.1            # s, stale command -> hold position
    effort_max_age_cycles: 3        # effort: a torque for a state older than 3 cycles is stale
    enable_timeout: 0.5             # s
    boot_timeout: 5.0               # s, configure waits this long for the drives' boot-up
    # autostart (none | configure | activate, default none) is left out on purpose: a
    # -p autostart:=configure on the command line then applies (rcl: a bare -p loses to
    # a later file's node section when an earlier file has a /** section, as vsa_arm.yaml).
    watchdog:
      max_missed_cycles: 3          # 6 ms at 500 Hz -> quick stop and report
    heartbeat:
      period: 0.005                 # s, bridge heartbeat
      consumer_time: 0.015          # s, drives quick-stop 15 ms after the last one (0x1016)
      drive_period: 0.1             # s, drives' heartbeat (0x1017)
    drive_reaction: quick_stop      # 0x6007 on communication loss
    quick_stop:
      hold: true                    # 0x605A = 6: stop and keep holding (the springs are loaded)
      deceleration: 20.0            # rad/s^2 at the output (0x6085)
    encoder:                        # ASSUMPTION: Omron E6B2-CWZ1X 1000 P/R (x4) on each motor
      lines: 1000                   #   shaft, before the 96:1 gearbox: 61115 counts/rad
      mount: motor                  #   at the output
    torque:
      rated: 0.09                   # N m, RE-35 continuous, must match each drive's 0x6076
      gear_efficiency: 0.7          # ASSUMPTION: 1 per mille = 0.09 x 96 x 0.7 / 1000 N m
      check_rated: true
    zeroing:
      mode: pose                    # the rig stands at these angles when configured
      motor_positions: [0.0, 0.0, 0.0, 0.0]   # rad: both springs at dl = 0, q = 0
      joint_positions: [0.0, 0.0]             # rad: hanging
      min_tension: 3.0              # N, zeroing.mode tension
    limits:
      position_min: -4.5            # rad, motor angle (joint limits +-2 rad, sum <= 3.1)
      position_max: 6.0
      torque: 6.0                   # N m at the output (= model actuator.motor_torque_limit)
      velocity: 8.0                 # rad/s, ASSUMPTION: RE-35 ~7300 rpm / 96
      acceleration: 40.0            # rad/s^2
      following_error: 0.2          # rad, CSP (0x6065)
      following_error_timeout: 0.05 # s (0x6066)
    joint_angle_source: tension     # tension (tension sensors + motor angles) | joint_encoder
    tension_source: sensor          # sensor | model (needs joint encoders)
    tension:                        # ASSUMPTION: each tendon's sensor on its drive's analog
      object_index: 8704            #   input 0x2200 (INTEGER16, mV; check the drive's EDS),
      object_subindex: 0            #   amplified to 0.01 N/mV (INT16 full scale 327 N > the
      newton_per_unit: [0.01, 0.01, 0.01, 0.01]   # 300 N a 6 N m motor can pull)
      offsets: [0.0, 0.0, 0.0, 0.0]
    joint_encoder:
      lines: 1000                   # on 0x60E4:01 of each joint's m1 drive, if used
    velocity_filter_tau: 0.0        # s, on the differenced theta (the PIDs' D term reads it)
    joint_velocity_filter_tau: 0.03 # s, on the differenced q (the decoupler's damping reads
                                    #   q'; q from tensions is noisy at low tension:
                                    #   dq = dF / (RJ F'), docs/hardware.md)

# On the rig the damping loop is slower than in simulation: the joint velocity comes
# through joint_velocity_filter_tau (30 ms: a pole at 33 rad/s) and the drives' CSP loop
# (below: p 150, d 6 -> ~49 rad/s) or the PIDs over a 2 ms bus cycle. The decoupler bounds
# the damping it injects by that bandwidth (docs/control.md).
# In position mode the bridge moves each drive's target at most at limits.acceleration
# (below): the damping keeps its motor_torque_reserve (0.3) of that, not of the 96 rad/s^2
# the motor torque gives. Asked more, the bridge's shaping lags the damping loop, and a
# large disturbance (a host stalled for 0.15 s during a move) settled into a lasting
# +-0.35 rad oscillation (docs/hardware.md).
/vsa_arm/decoupler:
  ros__parameters:
    motor_bandwidth: 33.0           # rad/s
    motor_acceleration_limit: 40.0  # rad/s^2, = the bridge's limits.acceleration

# The simulated rig (vsa_arm_launch --hardware --simulated-drives): the same facts as above,
# with encoders that start at arbitrary counts, so the bridge's zeroing is exercised.
/vsa_arm/drive_sim:
  ros__parameters:
    bus:
      interface: udp_multicast
      channel: 239.74.163.2
      port: 43113
      bitrate: 1000000
    shoulder_m1: {node_id: 1, direction: 1, power_on_counts: 1000}
    shoulder_m2: {node_id: 2, direction: 1, power_on_counts: -2000}
    elbow_m1: {node_id: 3, direction: 1, power_on_counts: 30000}
    elbow_m2: {node_id: 4, direction: -1, power_on_counts: 0}
    control_period: 0.001           # s, drive loops and plant step
    initial:
      joint_positions: [0.0, 0.0]
      motor_positions: [0.0, 0.0, 0.0, 0.0]
    encoder: {lines: 1000, mount: motor}
    torque: {rated: 0.09, gear_efficiency: 0.7}
    tension: {enabled: true, object_index: 8704, newton_per_unit: 0.01}
    joint_encoder: {lines: 0}       # 1000 to give the m1 drives joint encoders
    position_loop: {p: 150.0, i: 50.0, d: 6.0}   # the drives' CSP loop (ASSUMPTION)
    truth_rate: 100.0               # Hz, ~/joint_states and ~/motor_states
