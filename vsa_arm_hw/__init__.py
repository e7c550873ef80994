"""vsa_arm hardware: the CANopen (CiA 301/402) bridge to the rig's drives.

Pure cores (no rclpy): ``cia402`` (power state machine, controlword and
statusword), ``pdo`` (process data layout and codec), ``scaling`` (drive
units <-> SI), ``od`` (the object dictionary both sides use), ``params``
(the bridge's parameter schema), ``bridge_core`` (watchdog, limits, modes).
I/O without rclpy: ``bus`` (python-can + canopen: configure the drives, run
the SYNC cycle). The ROS 2 lifecycle node: ``hardware_bridge_node``.
"""
