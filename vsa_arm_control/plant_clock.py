"""The plant's time, read from the stamps of its states (pure, no rclpy).

A controller in a lockstep run takes its time from the states it works on
instead of its node clock (``time_source`` of the decoupler and motor_pid):
its updates, dt and timeouts then run in simulated time, exactly, with no
/clock delivery to it per step. ``tick(stamp_ns)`` says what a new state
means for a loop of period ``period_s``.
"""

UPDATE, REPEAT, WAIT = 'update', 'repeat', ''
DUE_FRACTION = 0.9       # of a period since the last update: an update is due (stamp jitter)


class PlantClock:
    """``now_ns``: the newest stamp seen (0 before any)."""

    def __init__(self, period_s=None):
        self.period_ns = None if period_s is None else period_s * 1e9
        self.now_ns = 0
        self.updated_ns = None           # stamp of the last update

    def tick(self, stamp_ns) -> str:
        """A state stamped ``stamp_ns``: UPDATE when a period has passed since the last
        update (which it now is), REPEAT for the last update's stamp again (a stalled
        lockstep plant republishing), WAIT otherwise."""
        self.now_ns = max(self.now_ns, stamp_ns)
        if self.updated_ns is None or (self.period_ns is not None and
                                       stamp_ns - self.updated_ns >= DUE_FRACTION *
                                       self.period_ns):
            self.updated_ns = stamp_ns
            return UPDATE
        return REPEAT if stamp_ns == self.updated_ns else WAIT
