#!/usr/bin/env python3
"""Does DDS security (SROS2) work with the pip Jazzy wheels?

    python benchmarks/sros2_check.py [--keep DIR]

Builds an SROS2-layout keystore with openssl only (no sros2 tooling on PyPI):
a self-signed CA (identity CA = permissions CA), signed governance (all
protection on), and one enclave per process (/talker, /listener: cert.pem,
key.pem, identity_ca.cert.pem, permissions_ca.cert.pem, governance.p7s,
permissions.p7s, S/MIME-signed with the CA). Then runs an rclpy talker and
listener (std_msgs/String, 4 s) as two processes under several environments
and prints, per case: messages received, exit codes, the first error lines.

Cases: plain (no security); Enforce with the keystore; Permissive with the
keystore; Enforce with an empty keystore; Permissive with an empty keystore;
listener secured + talker plain.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap

GOVERNANCE = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id_range><min>0</min><max>232</max></id_range></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"""

PERMISSIONS = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{enclave}">
      <subject_name>CN={enclave}</subject_name>
      <validity><not_before>2020-01-01T00:00:00</not_before>
        <not_after>2035-01-01T00:00:00</not_after></validity>
      <allow_rule>
        <domains><id_range><min>0</min><max>232</max></id_range></domains>
        <publish><topics><topic>*</topic></topics></publish>
        <subscribe><topics><topic>*</topic></topics></subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
"""

NODE = textwrap.dedent('''
    import sys, time, rclpy
    from rclpy.node import Node
    from std_msgs.msg import String
    role, enclave = sys.argv[1], sys.argv[2]
    args = ['--ros-args', '--enclave', enclave] if enclave != '-' else None
    rclpy.init(args=args)
    node = Node(role)
    got = []
    if role == 'talker':
        pub = node.create_publisher(String, 'chatter', 10)
        node.create_timer(0.05, lambda: pub.publish(String(data='hello')))
    else:
        node.create_subscription(String, 'chatter', lambda m: got.append(m.data), 10)
    end = time.monotonic() + 5.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print('RECEIVED', len(got))
    node.destroy_node()
    rclpy.try_shutdown()
''')


def sh(*cmd, cwd=None):
    subprocess.run(cmd, check=True, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def make_keystore(root):
    pub, priv, encl = (os.path.join(root, d) for d in ('public', 'private', 'enclaves'))
    for d in (pub, priv, encl):
        os.makedirs(d, exist_ok=True)
    ca_key, ca_cert = os.path.join(priv, 'ca.key.pem'), os.path.join(pub, 'ca.cert.pem')
    sh('openssl', 'ecparam', '-name', 'prime256v1', '-genkey', '-noout', '-out', ca_key)
    sh('openssl', 'req', '-new', '-x509', '-key', ca_key, '-out', ca_cert, '-days', '3650',
       '-subj', '/CN=sros2testCA', '-sha256')
    for name in ('identity_ca.cert.pem', 'permissions_ca.cert.pem'):
        os.symlink('ca.cert.pem', os.path.join(pub, name))
    gov = os.path.join(encl, 'governance.xml')
    with open(gov, 'w') as f:
        f.write(GOVERNANCE)
    sh('openssl', 'smime', '-sign', '-text', '-in', gov, '-out',
       os.path.join(encl, 'governance.p7s'), '-signer', ca_cert, '-inkey', ca_key)
    for enclave in ('talker', 'listener'):
        d = os.path.join(encl, enclave)
        os.makedirs(d)
        key, csr, cert = (os.path.join(d, n) for n in ('key.pem', 'req.csr', 'cert.pem'))
        sh('openssl', 'ecparam', '-name', 'prime256v1', '-genkey', '-noout', '-out', key)
        sh('openssl', 'req', '-new', '-key', key, '-out', csr, '-subj', rf'/CN=\/{enclave}')
        sh('openssl', 'x509', '-req', '-in', csr, '-CA', ca_cert, '-CAkey', ca_key,
           '-CAcreateserial', '-out', cert, '-days', '3650', '-sha256')
        for name in ('identity_ca.cert.pem', 'permissions_ca.cert.pem'):
            os.symlink(os.path.join('..', '..', 'public', 'ca.cert.pem'), os.path.join(d, name))
        os.symlink(os.path.join('..', 'governance.p7s'), os.path.join(d, 'governance.p7s'))
        perm = os.path.join(d, 'permissions.xml')
        with open(perm, 'w') as f:
            f.write(PERMISSIONS.format(enclave=f'/{enclave}'))
        sh('openssl', 'smime', '-sign', '-text', '-in', perm, '-out',
           os.path.join(d, 'permissions.p7s'), '-signer', ca_cert, '-inkey', ca_key)
    # The files verify as DDS Security expects them to:
    sh('openssl', 'smime', '-verify', '-in', os.path.join(encl, 'governance.p7s'),
       '-CAfile', ca_cert)
    sh('openssl', 'verify', '-CAfile', ca_cert, os.path.join(encl, 'talker', 'cert.pem'))


def run_case(script, base_env, talker_env, listener_env, domain):
    procs = {}
    for role, extra in (('listener', listener_env), ('talker', talker_env)):
        env = dict(base_env, ROS_DOMAIN_ID=str(domain), **extra)
        enclave = extra.get('_enclave', '-')
        env.pop('_enclave', None)
        procs[role] = subprocess.Popen([sys.executable, script, role, enclave], env=env,
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                       text=True)
    out = {}
    for role, p in procs.items():
        stdout, stderr = p.communicate(timeout=60)
        lines = [ln for ln in stderr.splitlines() if ln.strip()]
        received = [ln for ln in stdout.splitlines() if ln.startswith('RECEIVED')]
        out[role] = {'rc': p.returncode, 'stdout': received,
                     'stderr_first': lines[:6], 'stderr_last': lines[-2:]}
    return out


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument('--keep', help='directory for the keystore (default: a temp dir)')
    a = parser.parse_args(argv)
    root = a.keep or tempfile.mkdtemp(prefix='sros2_check_')
    keystore = os.path.join(root, 'keystore')
    empty = os.path.join(root, 'empty_keystore')
    os.makedirs(empty, exist_ok=True)
    make_keystore(keystore)
    script = os.path.join(root, 'node.py')
    with open(script, 'w') as f:
        f.write(NODE)
    base = {k: v for k, v in os.environ.items() if not k.startswith('ROS_SECURITY')}
    base['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

    def sec(strategy, store, enclave):
        return {'ROS_SECURITY_ENABLE': 'true', 'ROS_SECURITY_STRATEGY': strategy,
                'ROS_SECURITY_KEYSTORE': store, '_enclave': enclave}
    cases = {
        'plain': ({}, {}),
        'enforce_keystore': (sec('Enforce', keystore, '/talker'),
                             sec('Enforce', keystore, '/listener')),
        'permissive_keystore': (sec('Permissive', keystore, '/talker'),
                                sec('Permissive', keystore, '/listener')),
        'enforce_empty_keystore': (sec('Enforce', empty, '/talker'),
                                   sec('Enforce', empty, '/listener')),
        'permissive_empty_keystore': (sec('Permissive', empty, '/talker'),
                                      sec('Permissive', empty, '/listener')),
        'listener_secured_talker_plain': ({}, sec('Enforce', keystore, '/listener')),
    }
    results = {'keystore': keystore}
    for i, (name, (talker, listener)) in enumerate(cases.items()):
        results[name] = run_case(script, base, talker, listener, 221 + i)
        print(name, json.dumps(results[name], indent=1), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
