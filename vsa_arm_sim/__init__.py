"""vsa_arm simulation: 2-DOF arm plant, fixed-step integrator and the joint_sim node."""
