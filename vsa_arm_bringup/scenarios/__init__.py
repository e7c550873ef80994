"""The paper's experiments (sections III.B and IV, figs. 6-14) as scenarios.

One module per experiment: NAME, FIGURE, TITLE, PAPER (what the paper
reports), ``runs(quick=False)`` (the runs as pure data, definition.Run),
``metrics(run, trace)`` and optionally ``summary(results)``. The runners
(headless, ros) replay the runs, runner writes the files, figures draws the
paper's layout. ``vsa_arm scenario --list`` names them.
"""

import importlib

SCENARIOS = ('position_tracking', 'stiffness_tracking', 'decoupled', 'stiffness_staircase',
             'position_accuracy', 'impact_load', 'collision')


def names():
    """The scenario names, in the paper's figure order."""
    return list(SCENARIOS)


def get(name):
    """The scenario module ``name``; KeyError naming the known ones otherwise."""
    if name not in SCENARIOS:
        raise KeyError(f'unknown scenario {name!r}; known: {", ".join(SCENARIOS)}')
    return importlib.import_module(f'{__name__}.{name}')
