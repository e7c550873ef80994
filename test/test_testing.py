"""vsa_arm_bringup.testing and the run's isolation: test runs cannot collide.

Pins: a reserved ROS domain holds domain_coordinator's local port for that id
until released (another process cannot take the id meanwhile, and gets a
different one); an error in the body propagates as itself and releases the
id; nested reservations differ; this run's exported ROS_DOMAIN_ID
and a harness' domain are reserved and differ; importing the bringup modules
changes no environment variable; an unset or empty
ROS_AUTOMATIC_DISCOVERY_RANGE becomes LOCALHOST, a chosen range or the legacy
ROS_LOCALHOST_ONLY is left alone; localhost then becomes SYSTEM_DEFAULT with
the package's UDP-only profile (the run's own environment too), unless the
user chose VSA_ARM_TRANSPORT=shm, another range, a profile of their own or
another RMW; an unknown VSA_ARM_TRANSPORT is refused.
"""

import os
import socket
import subprocess
import sys

from domain_coordinator.impl import PORT_BASE
import pytest

from vsa_arm_bringup.environment import default_discovery_range, describe
from vsa_arm_bringup.testing import RosHarness, reserved_domain
from vsa_arm_control.config import find_params_file

PROFILE = str(find_params_file('fastdds_localhost_udp.xml'))

OTHER_RUN = """
from vsa_arm_bringup.testing import reserved_domain
with reserved_domain() as domain_id:
    print(domain_id, flush=True)
"""


def port_free(port):
    probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        probe.bind(('', port))
        return True
    except OSError:
        return False
    finally:
        probe.close()


def test_a_reserved_domain_holds_its_port_until_released():
    with reserved_domain() as domain_id:
        assert 1 <= domain_id <= 100
        assert not port_free(PORT_BASE + domain_id)
    assert port_free(PORT_BASE + domain_id)


def test_another_process_gets_another_domain_while_one_is_held():
    with reserved_domain() as mine, reserved_domain() as second:
        assert mine != second
        other = subprocess.run([sys.executable, '-c', OTHER_RUN], capture_output=True,
                               text=True, timeout=60, check=True)
        assert int(other.stdout) not in (mine, second)


def test_the_run_and_each_harness_have_their_own_reserved_domain(run_domain_id):
    assert os.environ['ROS_DOMAIN_ID'] == str(run_domain_id)
    if not os.environ.get('VSA_ARM_TRANSPORT') and not os.environ.get('RMW_IMPLEMENTATION'):
        assert describe().endswith('discovery range LOCALHOST (UDP only)')
    assert not port_free(PORT_BASE + run_domain_id)
    with RosHarness() as ros:
        assert ros.domain_id != run_domain_id
        assert ros.context.get_domain_id() == ros.domain_id
        assert not port_free(PORT_BASE + ros.domain_id)


def test_importing_the_bringup_modules_changes_no_environment():
    code = ('import os; before = dict(os.environ); '
            'import vsa_arm_bringup.testing, vsa_arm_bringup.cli, vsa_arm_bringup.launch; '
            'print(dict(os.environ) == before)')
    env = {k: v for k, v in os.environ.items()
           if k not in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                         text=True, timeout=60, check=True).stdout
    assert out.strip() == 'True'


@pytest.mark.parametrize('environ, expected', [
    ({}, 'LOCALHOST'),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': ''}, 'LOCALHOST'),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}, 'SUBNET'),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'OFF'}, 'OFF'),
    ({'ROS_LOCALHOST_ONLY': '1'}, None),
    ({'ROS_LOCALHOST_ONLY': '', 'ROS_AUTOMATIC_DISCOVERY_RANGE': ''}, 'LOCALHOST'),
])
def test_discovery_range_default(environ, expected):
    environ = dict(environ, VSA_ARM_TRANSPORT='shm')       # the range alone
    default_discovery_range(environ)
    assert environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == expected
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in environ


@pytest.mark.parametrize('environ, expected', [
    ({}, 'SYSTEM_DEFAULT'),
    ({'VSA_ARM_TRANSPORT': ''}, 'SYSTEM_DEFAULT'),
    ({'VSA_ARM_TRANSPORT': 'udp'}, 'SYSTEM_DEFAULT'),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}, 'SYSTEM_DEFAULT'),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}, 'SUBNET'),
    ({'ROS_LOCALHOST_ONLY': '1'}, None),
    ({'VSA_ARM_TRANSPORT': 'shm'}, 'LOCALHOST'),
    ({'FASTRTPS_DEFAULT_PROFILES_FILE': '/mine.xml'}, 'LOCALHOST'),
    ({'FASTRTPS_DEFAULT_PROFILES_FILE': '/mine/fastdds_localhost_udp.xml'}, 'LOCALHOST'),
    ({'FASTRTPS_DEFAULT_PROFILES_FILE': PROFILE,                   # inherited, with the
      'ROS_AUTOMATIC_DISCOVERY_RANGE': ''}, 'SYSTEM_DEFAULT'),     # range reset
    ({'FASTRTPS_DEFAULT_PROFILES_FILE': ''}, 'SYSTEM_DEFAULT'),
    ({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}, 'LOCALHOST'),
    ({'RMW_IMPLEMENTATION': ''}, 'SYSTEM_DEFAULT'),
])
def test_localhost_is_udp_only_by_default(environ, expected):
    environ = dict(environ)
    mine = environ.get('FASTRTPS_DEFAULT_PROFILES_FILE')
    default_discovery_range(environ)
    assert environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == expected
    profile = environ.get('FASTRTPS_DEFAULT_PROFILES_FILE')
    if expected == 'SYSTEM_DEFAULT':
        assert profile.endswith('fastdds_localhost_udp.xml') and os.path.isfile(profile)
        assert describe(environ).endswith('discovery range LOCALHOST (UDP only)')
        text = open(profile).read()
        assert '<useBuiltinTransports>false</useBuiltinTransports>' in text
        assert '<address>127.0.0.1</address>' in text
    else:
        assert profile == mine
        assert not describe(environ).endswith('(UDP only)')
    before = dict(environ)
    default_discovery_range(environ)                       # a child process does it again
    assert environ == before


def test_shm_turns_an_inherited_conversion_back():
    environ = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    default_discovery_range(environ)                       # a parent's
    environ['VSA_ARM_TRANSPORT'] = 'shm'
    default_discovery_range(environ)
    assert environ == {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'VSA_ARM_TRANSPORT': 'shm'}
    assert describe(environ).endswith('discovery range LOCALHOST')
    mine = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT', 'VSA_ARM_TRANSPORT': 'shm',
            'FASTRTPS_DEFAULT_PROFILES_FILE': '/mine.xml'}
    default_discovery_range(theirs := dict(mine))          # a user's own: left alone
    assert theirs == mine


def test_an_unknown_transport_is_refused():
    with pytest.raises(ValueError, match='VSA_ARM_TRANSPORT must be one of udp, shm'):
        default_discovery_range({'VSA_ARM_TRANSPORT': 'tcp'})


def test_an_os_error_in_the_body_propagates_and_releases_the_domain():
    with pytest.raises(FileNotFoundError):
        with reserved_domain() as domain_id:
            open('/no/such/file')
    assert port_free(PORT_BASE + domain_id)
