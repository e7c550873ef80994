"""Shared fixtures. Importing rclpy here makes the run fail (not skip) without ROS."""

import pytest
import rclpy  # noqa: F401  - a missing ROS install must be an error, not a skip

from vsa_arm_control.testing import RosHarness, isolate_environment

# Every test run gets its own ROS domain with localhost-only discovery, set
# before any context exists, so runs (and subprocesses they start) never meet.
RUN_DOMAIN_ID = isolate_environment()


@pytest.fixture
def ros():
    """A private rclpy context on a fresh domain, torn down after the test."""
    with RosHarness() as harness:
        yield harness
