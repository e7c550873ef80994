"""The ROS environment the launcher, the CLI, ArmClient and the test harness share.

Discovery is localhost-only unless the user chose otherwise: an unset *or
empty* ROS_AUTOMATIC_DISCOVERY_RANGE (rcl reads '' as SUBNET, i.e. multicast
discovery across the subnet) becomes LOCALHOST, unless the legacy
ROS_LOCALHOST_ONLY is set. Call it before rclpy.init: rcl reads the variable
when a context starts, and child processes inherit it.

Localhost traffic goes over UDP only, without Fast DDS's shared memory
(``VSA_ARM_TRANSPORT``: ``udp``, the default, or ``shm`` for Fast DDS's own
choice). The shared-memory transport does its port checks and port locks in
the publishing thread (the loop's, in rclpy), so a participant starting or a
process stopped on the machine could freeze a suite process for 0.33 s and
more (docs/faults.md). rmw_fastrtps keeps shared memory under LOCALHOST
whatever a profile says, so the range becomes SYSTEM_DEFAULT and the
package's Fast DDS profile (config/fastdds_localhost_udp.xml) keeps
discovery and data on 127.0.0.1. A participant set up either way discovers
the other (``ros2`` tools with LOCALHOST reach the suite). A profile of the
user's own (FASTRTPS_DEFAULT_PROFILES_FILE), another range or another RMW
is left as it is.
"""

import os

DISCOVERY_RANGE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
LOCALHOST_ONLY = 'ROS_LOCALHOST_ONLY'
DOMAIN_ID = 'ROS_DOMAIN_ID'
TRANSPORT = 'VSA_ARM_TRANSPORT'      # 'udp' (default) or 'shm' (Fast DDS's own choice)
TRANSPORTS = ('udp', 'shm')
PROFILES_FILE = 'FASTRTPS_DEFAULT_PROFILES_FILE'
LOCALHOST_UDP_PROFILE = 'fastdds_localhost_udp.xml'


def default_discovery_range(environ=None):
    """Localhost-only discovery when the user chose no range, over UDP only unless
    VSA_ARM_TRANSPORT=shm (LOCALHOST becomes SYSTEM_DEFAULT + the package's profile).

    ``environ`` defaults to os.environ. Idempotent, so a child process may call it
    again; VSA_ARM_TRANSPORT=shm in an environment this function converted (a
    parent's) turns it back to LOCALHOST. Returns the range now in force ('' when
    ROS_LOCALHOST_ONLY decides). ValueError for an unknown VSA_ARM_TRANSPORT.
    """
    environ = os.environ if environ is None else environ
    transport = environ.get(TRANSPORT) or 'udp'
    if transport not in TRANSPORTS:
        raise ValueError(f'{TRANSPORT} must be one of {", ".join(TRANSPORTS)}, got '
                         f'{transport!r}')
    if not environ.get(DISCOVERY_RANGE) and not environ.get(LOCALHOST_ONLY):
        environ[DISCOVERY_RANGE] = 'LOCALHOST'
    profile = environ.get(PROFILES_FILE)
    ours = _package_profile()
    fast_dds = (environ.get('RMW_IMPLEMENTATION') or 'rmw_fastrtps_cpp') == 'rmw_fastrtps_cpp'
    if transport == 'udp' and environ.get(DISCOVERY_RANGE) == 'LOCALHOST' and fast_dds \
            and (not profile or _same_file(profile, ours)):
        environ[DISCOVERY_RANGE] = 'SYSTEM_DEFAULT'
        environ[PROFILES_FILE] = ours
    elif transport == 'shm' and environ.get(DISCOVERY_RANGE) == 'SYSTEM_DEFAULT' \
            and profile and _same_file(profile, ours):
        environ[DISCOVERY_RANGE] = 'LOCALHOST'
        del environ[PROFILES_FILE]
    return environ.get(DISCOVERY_RANGE, '')


def _package_profile() -> str:
    from vsa_arm_control.config import find_params_file
    return str(find_params_file(LOCALHOST_UDP_PROFILE))


def _same_file(a, b) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def domain_id(environ=None) -> str:
    """ROS_DOMAIN_ID as rcl sees it ('0' when unset or empty)."""
    environ = os.environ if environ is None else environ
    return environ.get(DOMAIN_ID) or '0'


def describe(environ=None) -> str:
    """'ROS_DOMAIN_ID=N, discovery range R' for messages about what was (not) seen."""
    environ = os.environ if environ is None else environ
    if environ.get(DISCOVERY_RANGE) == 'SYSTEM_DEFAULT' \
            and _same_file(environ.get(PROFILES_FILE) or '', _package_profile()):
        return f'{DOMAIN_ID}={domain_id(environ)}, discovery range LOCALHOST (UDP only)'
    scope = environ.get(DISCOVERY_RANGE) or (
        f'{LOCALHOST_ONLY}={environ[LOCALHOST_ONLY]}' if environ.get(LOCALHOST_ONLY)
        else 'SUBNET (default)')
    return f'{DOMAIN_ID}={domain_id(environ)}, discovery range {scope}'
