"""Shared fixtures. Importing rclpy here makes the run fail (not skip) without ROS.

Every test run reserves its own ROS domain (ament's domain_coordinator: a local
port held for the run, so two runs at once never share one) and exports it with
localhost-only discovery for the session (as the suite sets it up:
vsa_arm_bringup.environment), so the run and the subprocesses it
starts never meet another run. Each RosHarness reserves a further domain of
its own for its lifetime. Nothing is set at import time.
"""

import os

import pytest
import rclpy  # noqa: F401  - a missing ROS install must be an error, not a skip

from vsa_arm_bringup.environment import DISCOVERY_RANGE, DOMAIN_ID, PROFILES_FILE, \
    default_discovery_range
from vsa_arm_bringup.testing import RosHarness, reserved_domain


@pytest.fixture(scope='session', autouse=True)
def run_domain_id():
    """This run's ROS_DOMAIN_ID, reserved and exported for the whole session."""
    with reserved_domain() as domain_id, pytest.MonkeyPatch.context() as env:
        env.setenv(DOMAIN_ID, str(domain_id))
        env.setenv(DISCOVERY_RANGE, 'LOCALHOST')
        default_discovery_range(converted := dict(os.environ))   # the suite's own localhost
        for name in (DISCOVERY_RANGE, PROFILES_FILE):           # setup (UDP only)
            if name in converted:
                env.setenv(name, converted[name])
        yield domain_id


@pytest.fixture
def ros():
    """A private rclpy context on a fresh reserved domain, torn down after the test."""
    with RosHarness() as harness:
        yield harness
