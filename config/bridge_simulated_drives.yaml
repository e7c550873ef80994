# hardware_bridge against drive_sim by hand (vsa_arm_launch --hardware --simulated-drives
# does this by itself): drive_sim's bus from hardware.yaml and the relaxed watchdogs the
# launcher sets with simulated drives (both ends share this machine's CPU). Give it last:
#   drive_sim --ros-args -r __ns:=/vsa_arm --params-file config/vsa_arm.yaml \
#       --params-file config/hardware.yaml
#   hardware_bridge --ros-args -r __ns:=/vsa_arm --params-file config/vsa_arm.yaml \
#       --params-file config/hardware.yaml --params-file config/bridge_simulated_drives.yaml
# (A bare -p bus.interface:=... would not do: a -p loses to hardware.yaml's node section,
# since vsa_arm.yaml's /** section comes first.)

/vsa_arm/hardware_bridge:
  ros__parameters:
    bus:
      interface: udp_multicast      # = drive_sim's bus in hardware.yaml
      channel: 239.74.163.2
      port: 43113
    watchdog:
      max_missed_cycles: 125        # 250 ms at 500 Hz (the rig: 3)
    heartbeat:
      consumer_time: 0.25           # s (the rig: 0.015)
    autostart: activate             # simulated drives: straight to active
