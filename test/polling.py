"""Test helper: poll a condition in wall time, for what runs in other threads or
processes (a bus, a drive simulator, a child process), not for ROS callbacks
(those need spinning: vsa_arm_bringup.testing.RosHarness.spin_until)."""

import time


def wait_for(predicate, timeout=10.0, period=0.005):
    """Poll ``predicate`` every ``period`` s until it is truthy or ``timeout`` s pass;
    return its last value (so ``assert wait_for(...)`` shows what it was)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(period)
    return predicate()
