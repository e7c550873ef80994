"""The ROS environment the launcher, the CLI, ArmClient and the test harness share.

Discovery is localhost-only unless the user chose otherwise: an unset *or
empty* ROS_AUTOMATIC_DISCOVERY_RANGE (rcl reads '' as SUBNET, i.e. multicast
discovery across the subnet) becomes LOCALHOST, unless the legacy
ROS_LOCALHOST_ONLY is set. Call it before rclpy.init: rcl reads the variable
when a context starts, and child processes inherit it.
"""

import os

DISCOVERY_RANGE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
LOCALHOST_ONLY = 'ROS_LOCALHOST_ONLY'
DOMAIN_ID = 'ROS_DOMAIN_ID'


def default_discovery_range(environ=None):
    """Set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST when the user chose no range.

    ``environ`` defaults to os.environ. Returns the range now in force
    ('' when ROS_LOCALHOST_ONLY decides).
    """
    environ = os.environ if environ is None else environ
    if not environ.get(DISCOVERY_RANGE) and not environ.get(LOCALHOST_ONLY):
        environ[DISCOVERY_RANGE] = 'LOCALHOST'
    return environ.get(DISCOVERY_RANGE, '')


def domain_id(environ=None) -> str:
    """ROS_DOMAIN_ID as rcl sees it ('0' when unset or empty)."""
    environ = os.environ if environ is None else environ
    return environ.get(DOMAIN_ID) or '0'


def describe(environ=None) -> str:
    """'ROS_DOMAIN_ID=N, discovery range R' for messages about what was (not) seen."""
    environ = os.environ if environ is None else environ
    scope = environ.get(DISCOVERY_RANGE) or (
        f'{LOCALHOST_ONLY}={environ[LOCALHOST_ONLY]}' if environ.get(LOCALHOST_ONLY)
        else 'SUBNET (default)')
    return f'{DOMAIN_ID}={domain_id(environ)}, discovery range {scope}'
