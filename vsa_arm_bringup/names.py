"""Fully qualified ROS names from what a user types (relative names go into a namespace)."""

from rclpy.exceptions import InvalidNamespaceException, InvalidNodeNameException, \
    InvalidTopicNameException
from rclpy.expand_topic_name import expand_topic_name
from rclpy.validate_full_topic_name import validate_full_topic_name
from rclpy.validate_namespace import validate_namespace
from rclpy.validate_node_name import validate_node_name


def resolve_topic(name, namespace):
    """Fully qualified topic or service name; ValueError if it is not a valid one."""
    try:
        full = expand_topic_name(name, 'vsa_arm_client', namespace)
        validate_full_topic_name(full)
    except (InvalidTopicNameException, ValueError) as e:
        raise ValueError(f'invalid topic name {name!r}: {e}') from None
    return full


def resolve_node(name, namespace):
    """Fully qualified node name; ValueError if it is not a valid one."""
    full = name if name.startswith('/') else f'{namespace.rstrip("/")}/{name}'
    ns, _, base = full.rpartition('/')
    try:
        validate_namespace(ns or '/')
        validate_node_name(base)
    except (InvalidNamespaceException, InvalidNodeNameException) as e:
        raise ValueError(f'invalid node name {name!r}: {e}') from None
    return full
