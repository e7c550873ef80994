"""What the launcher makes of the suite's /diagnostics (pure, no rclpy).

Each node reports its loop once a second and at once when its level changes
(vsa_arm_control.diagnostics). ``SuiteWatch`` keeps the newest report per
node and decides:

* ``loop()``: the plant's achieved step rate, its nominal rate and the
  real-time factor (simulated seconds per wall second), for the status line;
* ``warnings(now)``: a line at once when a node names an input *late*
  (its sender stalled: "joint_sim: shoulder_m1 late: 0.052 s old
  (shoulder_m1_pid not answering)", once until it is on time again), and
  throttled lines when a node missed more than MISSED_TOLERATED of its
  cycles since the last warning (the target: 99 % of cycles on time; named
  per node) or the simulation ran slower than real time (judged from the
  plant's second report window on: the first holds the suite's start);
* ``stalled(now)``: nodes that need the death policy, each named once until
  it recovers: one whose reports stopped for ``silence_timeout`` s (a hung
  process: a node reports on the steady clock even when simulated time
  stands still), and one that has named a stale input for
  ``stale_timeout`` s. The stale timeout is the longer one, so a hung plant
  is named before the controllers it starves. A node that never reported is
  not judged (its process is alive, or the exit policy would have spoken).
  A node whose process the launcher (re)started (``started``) is judged
  afresh, from the first report of that process on: a report naming another
  process (its ``pid`` value) is the predecessor's, delivered late, and is
  dropped. A status named '<node>: <part>' (a drive of the bridge) is its
  node's in this.

Times are arguments [s, one monotonic clock].
"""

from dataclasses import dataclass, field

ERROR = 2
MISSED_TOLERATED = 0.01          # fraction of a node's cycles it may miss without a warning
JUDGED_CYCLES = 500              # ... judged once it has run this many since the last warning
FULL_WINDOW = 0.5                # s: a report over a shorter window (a level change) is not
                                 #   the loop's rate
SLOWER_THAN_REAL_TIME = 0.99     # real-time factor below this: "behind real time"


def node_of(name):
    """The node a status name belongs to: '<node>' or '<node>: <part>' (e.g. a drive)."""
    return name.split(': ', 1)[0]


def _float(values, key):
    try:
        return float(values.get(key, ''))
    except ValueError:
        return None


@dataclass
class NodeState:
    seen: float                      # when its newest report came
    level: int = 0
    message: str = ''
    values: dict = field(default_factory=dict)
    full: dict = field(default_factory=dict)     # values of its newest report over FULL_WINDOW
    stale_since: float = None        # first report of the present run of stale inputs
    totals: tuple = None             # (cycles_total, missed_cycles_total) of the last report
    named: str = ''                  # the stall already reported ('' = none)
    late: frozenset = frozenset()    # the late inputs it names


class SuiteWatch:
    """The newest report of each node and the launcher's judgement of them."""

    def __init__(self, plant, silence_timeout=3.0, stale_timeout=6.0, warn_period=10.0):
        self.plant = set(plant)                  # node names whose rate is the loop's
        self.silence_timeout = silence_timeout
        self.stale_timeout = stale_timeout
        self.warn_period = warn_period
        self.nodes = {}                          # name -> NodeState
        self._missed = {}                        # name -> [cycles, missed] since the last warning
        self._slow = None                        # lowest real-time factor since the last one
        self._next_warning = 0.0
        self._late_lines = []                    # late inputs named since the last warnings()
        self._pids = {}                          # name -> pid of the process it runs in now

    def update(self, now, name, level, message, values):
        """A report of node ``name`` (its values as {key: text})."""
        pid = self._pids.get(node_of(name))
        if pid is not None and values.get('pid', pid) != pid:
            return                               # from the process before the restart
        node = self.nodes.get(name)
        if node is None:
            node = self.nodes[name] = NodeState(now)
        node.seen, node.level, node.message, node.values = now, level, message, dict(values)
        if (_float(values, 'window_s') or 0.0) >= FULL_WINDOW:
            node.full = node.values
        totals = (_float(values, 'cycles_total'), _float(values, 'missed_cycles_total'))
        if None not in totals:
            if node.totals is not None:
                counts = self._missed.setdefault(name, [0, 0])
                counts[0] += max(totals[0] - node.totals[0], 0)
                counts[1] += max(totals[1] - node.totals[1], 0)
            node.totals = totals
        late = frozenset(n for n in values.get('late_inputs', '').split(',') if n)
        if late - node.late:
            self._late_lines.append(f'{name}: {message}')
        node.late = late
        stale = level >= ERROR and values.get('stale_inputs')
        node.stale_since = (node.stale_since or now) if stale else None
        if not stale and node.named.startswith('stale'):
            node.named = ''
        if name in self.plant and node.full is node.values:
            rtf = _float(values, 'real_time_factor')
            # the plant's first window holds the suite's start (processes importing while
            # it steps): not judged
            window, total = _float(values, 'cycles'), _float(values, 'cycles_total')
            first = window is not None and total is not None and window >= total
            if rtf is not None and rtf < SLOWER_THAN_REAL_TIME and not first:
                self._slow = rtf if self._slow is None else min(self._slow, rtf)

    def forget(self, *names):
        """These nodes restarted: judge them afresh (from their next report)."""
        for name in names:
            self.nodes.pop(name, None)
            self._missed.pop(name, None)

    def started(self, names, pid):
        """These nodes now run in process ``pid``: forget them (and their parts' statuses,
        '<node>: <part>'), and take their reports from that process only."""
        names = set(names)
        self.forget(*(n for n in list(self.nodes) if node_of(n) in names))
        for name in names:
            self._pids[name] = str(pid)

    def loop(self):
        """(achieved Hz, nominal Hz or None, real-time factor) of the plant, or None."""
        for name in self.plant:
            node = self.nodes.get(name)
            if node is not None and node.full:
                return (_float(node.full, 'rate_achieved_hz'),
                        _float(node.full, 'rate_nominal_hz'),
                        _float(node.full, 'real_time_factor'))
        return None

    def warnings(self, now):
        """Lines to log now: inputs named late since the last call, and missed cycles and a
        slow simulation since the last ones, at most one batch per warn_period."""
        lines, self._late_lines = self._late_lines, []
        if now < self._next_warning:
            return lines
        missed = {n: (m, c + m) for n, (c, m) in self._missed.items()
                  if c + m >= JUDGED_CYCLES and m > MISSED_TOLERATED * (c + m)}
        if not missed and self._slow is None:
            return lines
        self._next_warning = now + self.warn_period
        if missed:
            per_node = ', '.join(f'{n} {m:.0f} of {total:.0f}'
                                 for n, (m, total) in sorted(missed.items()))
            lines.append(f'missed loop cycles ({per_node}): the machine does not keep up with '
                         f'the loop rate')
        if self._slow is not None:
            lines.append(f'simulated time runs slower than real time ({self._slow:.2f}x)')
        self._missed = {n: counts for n, counts in self._missed.items()
                        if sum(counts) < JUDGED_CYCLES}       # too few yet: keep counting
        self._slow = None
        return lines

    def stalled(self, now):
        """[(name, detail)] of the nodes that stalled since the last call (see the module)."""
        out = []
        for name, node in self.nodes.items():
            silent = now - node.seen
            if silent >= self.silence_timeout:
                if not node.named.startswith('silent'):
                    node.named = 'silent'
                    out.append((name, f'no /diagnostics for {silent:.1f} s'))
                continue
            if node.named.startswith('silent'):
                node.named = ''
            if node.stale_since is not None and now - node.stale_since >= self.stale_timeout \
                    and not node.named:
                node.named = 'stale'
                out.append((name, f'{node.message} (for {now - node.stale_since:.1f} s)'))
        return out
