"""Find and read the vsa_arm ROS params file (pure, no rclpy).

The same YAML is a ROS 2 params file (``--ros-args --params-file``) and the
source of the model for offline use (benchmarks, tests, scripts).
"""

import os
from pathlib import Path
import site
import sys

import yaml

from .model import ArmParams, with_overrides

PACKAGE = 'vsa_arm'
DEFAULT_FILE = 'vsa_arm.yaml'
NAMESPACE = '/vsa_arm'


def _candidate_share_dirs():
    try:  # colcon / ROS install: the ament index knows the share directory
        from ament_index_python.packages import get_package_share_directory
        yield Path(get_package_share_directory(PACKAGE))
    except Exception:  # noqa: BLE001 - PackageNotFoundError, KeyError, ImportError
        pass
    # pip: setup.py's data_files land under the install prefix
    yield Path(sys.prefix) / 'share' / PACKAGE
    yield Path(site.getuserbase()) / 'share' / PACKAGE
    # a source checkout (editable install, running from the repo)
    yield Path(__file__).resolve().parents[1]


def find_params_file(name: str = DEFAULT_FILE) -> Path:
    """Path of an installed config file, under colcon, pip or a source tree."""
    env = os.environ.get('VSA_ARM_PARAMS_FILE')
    if env and name == DEFAULT_FILE:
        return Path(env)
    tried = []
    for share in _candidate_share_dirs():
        path = share / 'config' / name
        if path.is_file():
            return path
        tried.append(str(path))
    raise FileNotFoundError(f'{name} not found; looked in: {", ".join(tried)}')


def load_params_file(path) -> dict:
    """The params file as {node pattern: {dotted parameter name: value}}."""
    with open(path, encoding='utf-8') as f:
        doc = yaml.safe_load(f) or {}
    out = {}
    for pattern, body in doc.items():
        flat = {}
        _flatten('', (body or {}).get('ros__parameters', {}), flat)
        out[pattern] = flat
    return out


def _flatten(prefix, tree, out):
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            _flatten(name + '.', value, out)
        else:
            out[name] = value


def node_parameters(path, node_fqn: str) -> dict:
    """Parameters a node with this fully qualified name gets from the file.

    Handles the exact name and the ``/**`` wildcard (what this package's file
    uses); the exact entry wins, as in rcl.
    """
    doc = load_params_file(path)
    merged = dict(doc.get('/**', {}))
    merged.update(doc.get(node_fqn, {}))
    merged.update(doc.get(node_fqn.lstrip('/'), {}))
    return merged


def arm_params_from_file(path=None) -> ArmParams:
    """The arm model (``model.*`` under ``/**``) from a params file."""
    flat = node_parameters(path or find_params_file(), '/**')
    model = {k[len('model.'):]: v for k, v in flat.items() if k.startswith('model.')}
    params = with_overrides(ArmParams(), model)
    params.validate()
    return params
