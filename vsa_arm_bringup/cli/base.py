"""What every ``vsa_arm`` verb shares: errors with exit codes, argument parsing, the client."""

import argparse
import math
import sys

from ..client import ArmClient, ArmError
from ..environment import describe
from ..messages import message_class
from ..names import resolve_node, resolve_topic

TIMEOUT = 5.0            # s, default wait for discovery, services, acknowledgements
GRAPH_TIMEOUT = 10.0     # s, for nodes/topics: a settled graph takes >= 3 s (graph.py)


class CliError(Exception):
    """A failure reported as ``vsa_arm <command>: error: ...`` with an exit code."""

    def __init__(self, message, code=1):
        super().__init__(message)
        self.code = code


class UsageError(CliError):
    def __init__(self, message):
        super().__init__(message, code=2)


def client(args):
    """An ArmClient on a private context and a hidden node (ArmError -> exit 1 in main)."""
    return ArmClient(namespace=args.namespace, timeout=args.timeout, name='_vsa_arm_cli')


def settled_graph(arm, timeout):
    """(GraphState, complete) once the graph has settled (vsa_arm_bringup.graph).

    CliError when no node is found; at the timeout an unsettled graph comes back
    with complete=False and a warning on stderr saying what was still missing.
    """
    state, settled = arm.wait_for_stable_graph(timeout)
    if not state.nodes:
        raise CliError(f'no node found within {timeout} s ({describe()})')
    if not settled:
        why = []
        if state.unnamed:
            why.append(f'{state.unnamed} endpoint(s) without a node name yet')
        if state.silent:
            why.append(f'no publisher seen yet for {", ".join(state.silent)}')
        print(f'vsa_arm: warning: the graph was still changing after {timeout} s '
              f'({"; ".join(why) or "discovery still in progress"}); the list may be '
              'incomplete (raise --timeout)', file=sys.stderr)
    return state, settled


def topic_name(name, namespace):
    try:
        return resolve_topic(name, namespace)
    except ValueError as e:
        raise UsageError(str(e)) from None


def node_name(name, namespace):
    try:
        return resolve_node(name, namespace)
    except ValueError as e:
        raise UsageError(str(e)) from None


def message_type(type_name):
    try:
        return message_class(type_name)
    except ValueError as e:
        raise UsageError(str(e)) from None


def joint_values(args, unit):
    """``args.joints`` (``['shoulder=0.5', ...]``) -> {'shoulder': 0.5}; finite floats,
    no repeats, at least one (UsageError otherwise)."""
    values = {}
    for item in args.joints:
        name, sep, text = item.partition('=')
        name = name.strip()
        if not sep or not name:
            raise UsageError(f'expected JOINT=VALUE, got {item!r}')
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f'{name}: {text!r} is not a number [{unit}]') from None
        if not math.isfinite(value):
            raise UsageError(f'{name}: value must be finite, got {text!r}')
        if name in values:
            raise UsageError(f'{name} given twice')
        values[name] = value
    if not values:
        raise UsageError(f'give at least one JOINT=VALUE [{unit}], e.g. shoulder=0.5')
    return values


def count(text):
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError('must be >= 0')
    return value


def seconds(text):
    value = float(text)
    if not value > 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError('must be a positive number of seconds')
    return value


__all__ = ['ArmError', 'CliError', 'UsageError', 'client', 'count', 'message_type',
           'joint_values', 'node_name', 'seconds', 'settled_graph', 'topic_name',
           'GRAPH_TIMEOUT', 'TIMEOUT']
