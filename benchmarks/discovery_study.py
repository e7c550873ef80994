#!/usr/bin/env python3
"""How long until a new participant's first message reaches a running one?

    python benchmarks/discovery_study.py [--trials 12] [ARM ...]

A subscriber process runs for the whole arm; a publisher process is started
``--trials`` times, one after the other, and publishes a Float64 holding the
wall time at which its publisher was made, every 5 ms for 8 s. Per trial: the
seconds from that time to the subscriber's first sample of it (the
publisher's Python and rclpy start are not counted; 0 when discovery was done
before the publisher existed). An arm names the subscriber's setup, then the
publisher's:

  udp   the suite's localhost setup (config/fastdds_localhost_udp.xml: UDP only,
        Fast DDS's 5 initial announcements in 0.5 s, then one every 0.5 s)
  udp3  the same profile with Fast DDS's own period (one every 3 s)
  udp20 the profile with 20 initial announcements in the first second
  shm   Fast DDS's own localhost transports (VSA_ARM_TRANSPORT=shm), as a
        ``ros2`` tool with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

Arms default to udp-udp udp3-udp3 udp20-udp20 shm-shm shm-udp. Prints the seconds per
trial and, per arm, the median, the largest and the trials over 1 s, then a
JSON line of all of it.
"""

import argparse
import json
import os
import re
import select
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
PROFILE = os.path.join(os.path.dirname(HERE), 'config', 'fastdds_localhost_udp.xml')

SUBSCRIBER = r'''
import time
from vsa_arm_bringup.environment import default_discovery_range
default_discovery_range()
import rclpy
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node('discovery_study_sub')
seen = set()

def first(msg):
    if msg.data not in seen:
        seen.add(msg.data)
        print(msg.data, time.time() - msg.data, flush=True)

node.create_subscription(Float64, 'discovery_study', first, 10)
print('ready', flush=True)
while True:
    rclpy.spin_once(node, timeout_sec=0.05)
'''

PUBLISHER = r'''
import time
from vsa_arm_bringup.environment import default_discovery_range
default_discovery_range()
import rclpy
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node('discovery_study_pub')
publisher = node.create_publisher(Float64, 'discovery_study', 10)
msg = Float64(data=time.time())
end = time.monotonic() + 8.0
while time.monotonic() < end:
    publisher.publish(msg)
    time.sleep(0.005)
'''


def variant_profiles():
    """{setup: a variant of the package's profile}: udp3 without its discovery_config
    (Fast DDS's own timing), udp20 with 20 initial announcements 50 ms apart."""
    with open(PROFILE) as f:
        text = f.read()
    twenty = ('<discovery_config><initialAnnouncements><count>20</count><period><sec>0</sec>'
              '<nanosec>50000000</nanosec></period></initialAnnouncements>')
    variants = {'udp3': re.sub(r'\s*<discovery_config>.*?</discovery_config>', '', text,
                               flags=re.S),
                'udp20': text.replace('<discovery_config>', twenty, 1)}
    paths = {}
    for setup, variant in variants.items():
        fd, paths[setup] = tempfile.mkstemp(prefix=f'vsa_{setup}_', suffix='.xml')
        with os.fdopen(fd, 'w') as f:
            f.write(variant)
    return paths


def environment(setup, domain, profiles):
    env = {k: v for k, v in os.environ.items()
           if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'VSA_ARM_TRANSPORT')}
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    if setup == 'shm':
        env['VSA_ARM_TRANSPORT'] = 'shm'
    elif setup in profiles:
        env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='SYSTEM_DEFAULT',
                   FASTRTPS_DEFAULT_PROFILES_FILE=profiles[setup])
    return env


def run_arm(arm, trials, domain, profiles):
    """Seconds to the first sample per trial (None: none within 9 s)."""
    sub_setup, pub_setup = arm.split('-')
    sub = subprocess.Popen([sys.executable, '-c', SUBSCRIBER], stdout=subprocess.PIPE, text=True,
                           env=environment(sub_setup, domain, profiles))
    try:
        if sub.stdout.readline().strip() != 'ready':
            raise RuntimeError('the subscriber did not start')
        seconds = []
        for _ in range(trials):
            started = time.time()
            pub = subprocess.Popen([sys.executable, '-c', PUBLISHER],
                                   env=environment(pub_setup, domain, profiles))
            seconds.append(None)
            while select.select([sub.stdout], [], [], 9.0)[0]:
                made, delay = map(float, sub.stdout.readline().split())
                if made >= started:             # not a late sample of an earlier trial
                    seconds[-1] = round(max(delay, 0.0), 3)
                    break
            pub.wait(30)
        return seconds
    finally:
        sub.kill()
        sub.wait()


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument('arms', nargs='*', default=['udp-udp', 'udp3-udp3', 'udp20-udp20',
                                                    'shm-shm', 'shm-udp'])
    parser.add_argument('--trials', type=int, default=12)
    a = parser.parse_args(argv)
    sys.path.insert(0, os.path.dirname(HERE))
    from vsa_arm_bringup.testing import reserved_domain
    profiles = variant_profiles()
    out = {}
    try:
        for arm in a.arms:
            with reserved_domain() as domain:
                out[arm] = run_arm(arm, a.trials, domain, profiles)
            got = sorted(s for s in out[arm] if s is not None)
            print(f'{arm:10s} median {statistics.median(got) if got else None} s, largest '
                  f'{got[-1] if got else None} s, over 1 s: {sum(s > 1.0 for s in got)}, '
                  f'none: {out[arm].count(None)} of {a.trials}   {out[arm]}', flush=True)
    finally:
        for path in profiles.values():
            os.unlink(path)
    print(json.dumps(out))
    return 0


if __name__ == '__main__':
    sys.exit(main())
