"""Bringup of the vsa_arm suite: the launcher (vsa_arm_launch), the CLI (vsa_arm),
the one client API (client.ArmClient) and the test harness (testing)."""
