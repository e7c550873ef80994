"""ArmClient: the one client API to a running vsa_arm suite.

    from vsa_arm_bringup.client import ArmClient

    with ArmClient() as arm:                  # own context + hidden node, namespace /vsa_arm
        arm.wait_until_ready(timeout=20.0)
        arm.set_stiffness(shoulder=6.0)       # decoupler shoulder.stiffness [N m/rad]
        arm.send_setpoint(shoulder=0.5, elbow=0.2)            # q_d [rad], acknowledged
        assert arm.wait_until_at({'shoulder': 0.5, 'elbow': 0.2}, tol=0.01, stiffness=(6.0, 5.0))
        print(arm.positions(), arm.stiffness(), arm.decoupler_status())

Shaped like nav2_simple_commander's BasicNavigator: blocking calls with
timeouts over a node. Built on a node you give it, with the executor that
spins it (the test harness, the launcher), or on a private context and a
hidden node of its own (scripts, the ``vsa_arm`` CLI). The CLI verbs,
SuiteHarness and the launcher's status line and demo all go through it; the
generic calls (graph, echo, publish, parameters, services) are RosClient's.
"""

import math
import time

from rcl_interfaces.msg import ParameterType
from rclpy.qos import DurabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from vsa_arm_control.model import JOINTS
from vsa_arm_control.ros_common import joint_state

from .ros_client import ArmError, RosClient  # noqa: F401 - ArmError is part of this API

STALE_AFTER = 1.0         # s, joint_states older than this are not "flowing"
STATE_STREAMS = (('joint_states', JointState), ('joint_stiffness', Float64MultiArray),
                 ('decoupler/status', Float64MultiArray))


class ArmClient(RosClient):
    """Command and watch the suite in ``namespace`` (see RosClient for node/executor).

    joints: the decoupler's joint names, the order of joint_stiffness.
    """

    def __init__(self, node=None, executor=None, *, joints=JOINTS, **kwargs):
        super().__init__(node, executor, **kwargs)
        self.joints = list(joints)
        self._decoupler_joints = None
        self._decoupler_limits = None

    def joint_state(self):
        """The newest joint_states message (q, q', tau_E), or None."""
        return self.latest('joint_states', JointState)

    def positions(self):
        """Measured q [rad] by joint name, or None."""
        msg = self.joint_state()
        return dict(zip(msg.name, msg.position)) if msg else None

    def velocities(self):
        """Measured q' [rad/s] by joint name, or None."""
        msg = self.joint_state()
        return dict(zip(msg.name, msg.velocity)) if msg else None

    def stiffness(self):
        """Actual K [N m/rad] by joint name (joint_stiffness, joints order), or None."""
        msg = self.latest('joint_stiffness', Float64MultiArray)
        return dict(zip(self.joints, msg.data)) if msg else None

    def decoupler_status(self):
        """decoupler/status as {joint: {field: value}} from its layout labels, or None."""
        msg = self.latest('decoupler/status', Float64MultiArray)
        return status_by_joint(msg) if msg else None

    def missing(self):
        """What the suite lacks to take commands: [] once the decoupler is there and a
        plant publishes joint_states that arrive here."""
        lacks = []
        decoupler = self.resolve_node('decoupler')
        if decoupler not in self.node_names():
            lacks.append(f'node {decoupler}')
        topic = self.resolve('joint_states')
        if not self.node.count_publishers(topic):
            lacks.append(f'a plant publishing {topic}')
        else:
            self.joint_state()
            age = self.age(topic)
            if age is None or age > STALE_AFTER:
                lacks.append(f'messages on {topic}')
        return lacks

    def is_ready(self):
        return not self.missing()

    def wait_until_ready(self, timeout=None):
        """Spin until ``missing()`` is empty; ArmError naming what is missing otherwise.

        Also subscribes the state streams, so that positions(), stiffness() and
        decoupler_status() have data when it returns.
        """
        timeout = self._t(timeout)
        for topic, msg_type in STATE_STREAMS:
            self.stream(topic, msg_type)
        if not self.spin_until(self.is_ready, timeout):
            raise ArmError(f'suite not ready within {timeout} s, missing: '
                           f'{"; ".join(self.missing())}; {self.hint()}')

    def wait_until_at(self, positions, tol=0.01, stiffness=None, k_rtol=0.02, hold=0.5,
                      timeout=20.0):
        """Spin until q is within ``tol`` [rad] of ``positions`` ({joint: rad}) and, when
        ``stiffness`` is given ({joint: K} or joints order), K within ``k_rtol`` of it,
        both for ``hold`` s; False at ``timeout``."""
        if stiffness is not None and not isinstance(stiffness, dict):
            stiffness = dict(zip(self.joints, stiffness))
        since = None

        def there():
            nonlocal since
            ok = _within(self.positions(), positions, lambda want: tol)
            if ok and stiffness:
                ok = _within(self.stiffness(), stiffness, lambda want: k_rtol * abs(want))
            now = time.monotonic()
            if not ok:
                since = None
                return False
            since = now if since is None else since
            return now - since >= hold
        return bool(self.spin_until(there, timeout))

    # --- commands --------------------------------------------------------------------

    def send_setpoint(self, positions=None, *, timeout=None, **joints):
        """Send q_d [rad] by joint name on joint_setpoint, acknowledged by its readers.

        It waits for the decoupler among the topic's subscribers (ArmError without
        it: a recorder or a probe is not who must get it), then checks the joint
        names and values against the decoupler's ``joints`` and joint limits
        (``model.limits.*``): it would only log its refusal, so an ArmError says it
        here. Returns the values.
        """
        values = finite_values({**(positions or {}), **joints}, 'rad')
        topic = self.resolve('joint_setpoint')
        pub = self.publisher(topic, JointState, 1, timeout)
        decoupler = self.resolve_node('decoupler')

        def decoupler_matched():   # another reader (a recorder) may match first: wait for it
            infos = self.node.get_subscriptions_info_by_topic(topic)
            matchable = [i for i in infos       # a transient-local reader never matches ours
                         if i.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL]
            return decoupler in self.subscriber_nodes(topic, 0.0) and \
                pub.get_subscription_count() >= len(matchable)
        if not self.spin_until(decoupler_matched, self._t(timeout)):
            raise ArmError(f'{decoupler} is not subscribed to {topic} (subscribers: '
                           f'{", ".join(self.subscriber_nodes(topic, 0.0)) or "none"}); '
                           f'{self.hint()}')
        self._check_joints(values, timeout)
        self._check_limits(values, timeout)
        self._publish_acked(pub, joint_state(values, values.values()), timeout)
        return values

    def set_stiffness(self, stiffness=None, *, timeout=None, **joints):
        """Set the decoupler's ``<joint>.stiffness`` K_d [N m/rad] through SetParameters.

        Returns one rcl_interfaces SetParametersResult per joint; a refused one
        has ``successful`` False and the node's ``reason``.
        """
        values = finite_values({**(stiffness or {}), **joints}, 'N m/rad')
        self._check_joints(values, timeout)
        return self.set_parameters('decoupler', {f'{j}.stiffness': k for j, k in values.items()},
                                   timeout)

    def decoupler_joints(self, timeout=None):
        """The decoupler's read-only ``joints`` parameter (cached), or None if it has none."""
        if self._decoupler_joints is None:
            value = self.get_parameter_values('decoupler', ['joints'], timeout)[0]
            if value.type == ParameterType.PARAMETER_STRING_ARRAY:
                self._decoupler_joints = list(value.string_array_value)
        return self._decoupler_joints

    def decoupler_limits(self, timeout=None):
        """{joint: (lower, upper) [rad]} of the decoupler's read-only joint limits (cached),
        or None if it has none."""
        if self._decoupler_limits is None:
            joints = self.decoupler_joints(timeout)
            got = self.get_parameters('decoupler', ['model.limits.lower',
                                                    'model.limits.upper'], timeout)
            lower, upper = got['model.limits.lower'], got['model.limits.upper']
            self._decoupler_limits = dict(zip(joints, zip(lower, upper))) \
                if joints and lower is not None and upper is not None else {}
        return self._decoupler_limits or None

    def _check_limits(self, values, timeout):
        limits = self.decoupler_limits(timeout) or {}
        for joint, q in values.items():
            if joint in limits and not limits[joint][0] <= q <= limits[joint][1]:
                raise ArmError(f'{joint} {q:g} rad outside the joint limits '
                               f'[{limits[joint][0]:g}, {limits[joint][1]:g}] rad: the '
                               'decoupler would refuse it; not sent')

    def _check_joints(self, names, timeout):
        joints = self.decoupler_joints(timeout)
        unknown = [n for n in names if joints is not None and n not in joints]
        if unknown:
            raise ArmError(f'unknown joint(s) {", ".join(unknown)}; the decoupler has joints '
                           f'{", ".join(joints)}')


def finite_values(values, unit):
    """{name: float}, ValueError for none at all or a value that is not a finite number."""
    if not values:
        raise ValueError(f'no joint given; e.g. shoulder=0.5 [{unit}]')
    out = {}
    for name, value in values.items():
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f'{name}: value must be finite [{unit}], got {value}')
        out[name] = value
    return out


def _within(measured, wanted, tolerance):
    """True when every wanted value is measured and within tolerance(wanted)."""
    return measured is not None and all(
        name in measured and abs(measured[name] - want) <= tolerance(want)
        for name, want in wanted.items())


def status_by_joint(msg):
    """decoupler/status as {joint: {field: value}}, from its two labelled dimensions
    ('joints:shoulder,elbow' and 'q_command,...'); None without those labels."""
    dims = msg.layout.dim
    if len(dims) != 2 or not dims[0].label.startswith('joints:'):
        return None
    joints = dims[0].label[len('joints:'):].split(',')
    fields = dims[1].label.split(',')
    data = list(msg.data)
    n = len(fields)
    return {joint: dict(zip(fields, data[i * n:(i + 1) * n])) for i, joint in enumerate(joints)}
