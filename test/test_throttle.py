"""Pins the per-kind warning throttle (inputs.Throttle) and the refusal counts built on it
(inputs.Rejections): one log per key per period, every refusal counted."""

from vsa_arm_control.inputs import Rejections, Throttle


def test_a_key_is_due_at_most_once_per_period_and_keys_are_apart():
    t = Throttle(2.0)
    assert t.due('a', 10.0) and not t.due('a', 11.9) and t.due('a', 12.0)
    assert t.due('b', 11.9)                  # another kind is not held back by 'a'


def test_every_refusal_is_counted_but_logged_once_per_period():
    r = Rejections(1.0)
    logged = [r.refuse('joint_setpoint', f'bad {i}', 0.1 * i) for i in range(15)]
    assert logged == [True] + [False] * 9 + [True] + [False] * 4
    assert r.counts == {'joint_setpoint': 15} and r.last['joint_setpoint'] == 'bad 14'
    assert r.total() == 15
