"""The nodes of the vsa_arm suite: what the launcher starts and the harness builds."""

from dataclasses import dataclass, field
import importlib
import sys
import tempfile

from rclpy.parameter import Parameter
import yaml

from vsa_arm_control.model import MOTORS

LAUNCHER_NODE = 'vsa_arm_launch'   # the launcher's own node (status line, demo)


@dataclass(frozen=True)
class NodeSpec:
    """One node of the suite: where its class lives and what it is called."""

    name: str                   # node name, e.g. 'shoulder_m1_pid'
    module: str                 # python module with main() and the Node class
    cls: str                    # Node subclass in that module
    parameters: dict = field(default_factory=dict)   # overrides of the params file

    def command(self, namespace, params_files):
        """argv of this node as its own process (later params files win)."""
        argv = [sys.executable, '-m', self.module, '--ros-args',
                '-r', f'__ns:={namespace}', '-r', f'__node:={self.name}']
        for path in params_files:
            argv += ['--params-file', str(path)]
        return argv

    def create(self, context, namespace):
        """The node in this process (the context carries the params file)."""
        node_cls = getattr(importlib.import_module(self.module), self.cls)
        overrides = [Parameter(k, value=v) for k, v in self.parameters.items()]
        return node_cls(node_name=self.name, context=context, namespace=namespace,
                        parameter_overrides=overrides)


def control_nodes():
    """The hardware-independent part: decoupler, one PID per motor, the estimator."""
    return [NodeSpec('decoupler', 'vsa_arm_control.decoupler_node', 'DecouplerNode')] + [
        NodeSpec(f'{m}_pid', 'vsa_arm_control.motor_pid_node', 'MotorPidNode', {'motor': m})
        for m in MOTORS] + [
        NodeSpec('estimator', 'vsa_arm_control.estimator_node', 'EstimatorNode')]


def plant_nodes():
    """What closes the loop: the simulated arm (the hardware bridge will go here)."""
    return [NodeSpec('joint_sim', 'vsa_arm_sim.joint_sim_node', 'JointSimNode')]


def suite():
    return control_nodes() + plant_nodes()


def build_in_process(context, namespace, specs=None):
    """Create the suite's nodes in one process (used by --single-process and tests)."""
    return [spec.create(context, namespace) for spec in (specs or suite())]


def overrides_file(overrides, namespace):
    """A params file with {node name: {parameter: value}} under each full node name.

    ``-p name:=value`` would lose against a node-specific entry of the main
    file (rcl: /ns/node beats the wildcard a bare -p becomes); a second
    ``--params-file`` with node-specific entries wins, being later.
    """
    doc = {f'{namespace.rstrip("/")}/{node}': {'ros__parameters': dict(values)}
           for node, values in overrides.items() if values}
    handle = tempfile.NamedTemporaryFile('w', prefix='vsa_arm_overrides_', suffix='.yaml',
                                         delete=False)
    with handle:
        yaml.safe_dump(doc, handle)
    return handle.name
