"""The nodes of the vsa_arm suite: what the launcher starts and the harness builds.

``suite()`` lists the nodes; ``process_groups(layout)`` says which run
together in one OS process:

* ``two`` (the launcher's default): ``control`` (decoupler and the four
  motor_pid nodes on one executor) and ``plant`` (``plant_nodes()``, the
  simulated arm, or the hardware_bridge). A PID still is one node per motor;
  only the process is shared, so the loop's messages between them stay
  in-process. With simulated drives (``vsa_arm_launch --hardware
  --simulated-drives``) drive_sim is a third process, ``drives``, started
  before the bridge's (the bridge finds the drives booted when it configures)
  and stopped after it (the bridge's quick stop on shutdown has drives to
  answer it).
* ``single``: everything in one process (fastest to start; lockstep's default).
* ``per-node``: one process per node (each one isolated, the most CPU).

``lockstep(specs)``: the same nodes on the simulator's clock, each with its
``lockstep`` parameters: the plant steps on the motor commands and publishes
/clock; the decoupler, the PIDs and the estimator take the plant's time from
the stamps of the states they work on (``time_source``), so their updates,
dt and timeouts run in simulated time without a /clock delivery to each of
them per step (a /clock subscription is a callback per step, even for an
idle node); any other node gets use_sim_time.
"""

import copy
from dataclasses import dataclass, field, replace
import importlib
import sys
import tempfile

from rclpy.parameter import Parameter
import yaml

from vsa_arm_control.model import MOTORS

LAUNCHER_NODE = 'vsa_arm_launch'   # the launcher's own node (status line, demo)
LAYOUTS = ('two', 'single', 'per-node')
PLANT_NODES = ('joint_sim', 'hardware_bridge')   # what closes the loop: started last
DRIVE_NODES = ('drive_sim',)                     # what the bridge talks to: before it
SIM_TIME = {'use_sim_time': True}


@dataclass(frozen=True)
class NodeSpec:
    """One node of the suite: where its class lives and what it is called."""

    name: str                   # node name, e.g. 'shoulder_m1_pid'
    module: str                 # python module with main() and the Node class
    cls: str                    # Node subclass in that module
    parameters: dict = field(default_factory=dict)   # overrides of the params file
    lockstep: dict = field(default_factory=lambda: dict(SIM_TIME))   # ... added by lockstep()

    def command(self, namespace, params_files):
        """argv of this node as its own process, as ``ros2 run`` would start it (later
        params files win)."""
        return [sys.executable, '-m', self.module, *ros_arguments(
            namespace, params_files, ['-r', f'__node:={self.name}'])]

    def create(self, context, namespace):
        """The node in this process (the context carries the params file)."""
        node_cls = getattr(importlib.import_module(self.module), self.cls)
        overrides = [Parameter(k, value=v) for k, v in self.parameters.items()]
        return node_cls(node_name=self.name, context=context, namespace=namespace,
                        parameter_overrides=overrides)


def ros_arguments(namespace, params_files, extra=()):
    """``--ros-args -r __ns:=NS [extra] --params-file F ...``."""
    argv = ['--ros-args', '-r', f'__ns:={namespace}', *extra]
    for path in params_files:
        argv += ['--params-file', str(path)]
    return argv


def group_command(specs, namespace, params_files, hold=False):
    """argv of one process running ``specs`` (vsa_arm_bringup.node_group); ``hold``: it
    imports, then waits for a line on stdin before starting ROS."""
    argv = [sys.executable, '-m', 'vsa_arm_bringup.node_group'] + (['--hold'] if hold else [])
    for spec in specs:
        argv += ['--node', f'{spec.name}={spec.module}:{spec.cls}']
    return argv + ros_arguments(namespace, params_files)


def control_nodes():
    """The hardware-independent part: decoupler, one PID per motor, the estimator."""
    return [NodeSpec('decoupler', 'vsa_arm_control.decoupler_node', 'DecouplerNode',
                     lockstep={'time_source': 'joint_states'})] + [
        NodeSpec(f'{m}_pid', 'vsa_arm_control.motor_pid_node', 'MotorPidNode', {'motor': m},
                 lockstep={'time_source': 'motor_states'}) for m in MOTORS] + [
        NodeSpec('estimator', 'vsa_arm_control.estimator_node', 'EstimatorNode',
                 lockstep={'time_source': 'joint_states'})]


def plant_nodes():
    """What closes the loop in simulation: the simulated arm (on hardware it is the
    hardware_bridge: vsa_arm_hw.launch_specs.hardware_suite)."""
    return [NodeSpec('joint_sim', 'vsa_arm_sim.joint_sim_node', 'JointSimNode',
                     lockstep={'lockstep': True, 'publish_clock': True})]


def suite():
    return control_nodes() + plant_nodes()


def start_rank(spec):
    """0 for a controller, 1 for simulated drives, 2 for the plant (the start order)."""
    return 2 if spec.name in PLANT_NODES else 1 if spec.name in DRIVE_NODES else 0


def process_groups(layout='two', specs=None):
    """{process name: [NodeSpec]} for a layout (LAYOUTS), in start order: the plant last,
    so that no controller sees a state before all of them run, simulated drives before
    the bridge (see the module docstring)."""
    specs = list(specs or suite())
    if layout == 'single':
        return {'suite': specs}
    if layout == 'per-node':
        return {s.name: [s] for s in sorted(specs, key=start_rank)}
    if layout == 'two':
        groups = {name: [s for s in specs if start_rank(s) == rank]
                  for rank, name in enumerate(('control', 'drives', 'plant'))}
        return {name: group for name, group in groups.items() if group or name != 'drives'}
    raise ValueError(f'layout must be one of {", ".join(LAYOUTS)}, got {layout!r}')


def lockstep(specs):
    """The specs on the simulator's clock: each with its ``lockstep`` parameters added."""
    return [replace(s, parameters={**s.parameters, **s.lockstep}) for s in specs]


def build_in_process(context, namespace, specs=None):
    """Create the suite's nodes in one process (used by --single-process and tests)."""
    return [spec.create(context, namespace) for spec in (specs or suite())]


def nested(values: dict) -> dict:
    """{'bus.port': 1} -> {'bus': {'port': 1}}: a params file's nesting of dotted names."""
    out = {}
    for name, value in values.items():
        *groups, leaf = name.split('.')
        level = out
        for group in groups:
            level = level.setdefault(group, {})
            if not isinstance(level, dict):
                raise ValueError(f'parameter {name!r}: {group!r} is a parameter too')
        if isinstance(level.get(leaf), dict):
            raise ValueError(f'parameter {name!r} is also a group of parameters')
        level[leaf] = copy.deepcopy(value)      # never a caller's dict to fill in
    return out


def overrides_file(overrides, namespace):
    """A params file with {node name: {parameter: value}} under each full node name.

    ``-p name:=value`` would lose against a node-specific entry of the main
    file (rcl: /ns/node beats the wildcard a bare -p becomes); a second
    ``--params-file`` with node-specific entries wins, being later. Dotted names
    are written nested, as the shipped files write them: rcl lets a dotted
    ``bus.port`` lose to a nested ``bus: {port: ...}`` that two earlier files set.
    """
    doc = {f'{namespace.rstrip("/")}/{node}': {'ros__parameters': nested(values)}
           for node, values in overrides.items() if values}
    handle = tempfile.NamedTemporaryFile('w', prefix='vsa_arm_overrides_', suffix='.yaml',
                                         delete=False)
    with handle:
        yaml.safe_dump(doc, handle)
    return handle.name
