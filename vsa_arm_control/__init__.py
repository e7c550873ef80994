"""vsa_arm control: joint model, decoupler and motor PID (pure cores + rclpy nodes)."""
