"""The scenarios' figures, laid out like the paper's (matplotlib, no display needed).

One ``draw_<scenario>(fig, results)`` per scenario; ``save_figure`` adds the
title and writes a PNG (100 dpi). Angles in rad, stiffness in N m/rad,
forces in N, as in the result files.
"""

import math

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 - after the backend choice

import numpy as np  # noqa: E402

DPI = 100
PANEL = 'abcdefgh'


def _label(ax, i, text):
    ax.set_title(f'({PANEL[i]}) {text}', fontsize=9, loc='left')


def _finish(ax, ylabel, xlabel='t [s]'):
    ax.set_ylabel(ylabel, fontsize=8)
    ax.set_xlabel(xlabel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, alpha=0.3)


def _k(r):
    """'K_d 2 (used 4.93)' for a run's stiffness input."""
    k = r.run.inputs.get('stiffness')
    used = r.metrics.get('stiffness_used')
    text = f'{k:g}' if isinstance(k, (int, float)) else str(k)
    if used is not None and isinstance(k, (int, float)) and abs(used - k) > 0.01:
        text += f' (used {used:.2f})'
    return text


def draw_position_tracking(fig, results):
    axes = fig.subplots(2, 2)
    for col, wave in enumerate(('square', 'sine')):
        rs = [r for r in results if r.run.inputs['waveform'] == wave]
        ax, err = axes[0][col], axes[1][col]
        if rs:
            t = rs[0].trace.t
            ax.plot(t, rs[0].run.setpoints(t)[:, 0], 'k--', lw=1, label='q_d')
        for r in rs:
            tr = r.trace
            ax.plot(tr.t, tr.q[:, 0], lw=1, label=f'K {_k(r)}')
            err.plot(tr.t, r.run.setpoints(tr.t)[:, 0] - tr.q[:, 0], lw=1)
        _label(ax, 2 * col, f'{wave} tracking, shoulder')
        _label(err, 2 * col + 1, f'{wave} error q_d - q')
        _finish(ax, 'q [rad]')
        _finish(err, 'error [rad]')
        ax.legend(fontsize=7)


def draw_stiffness_tracking(fig, results):
    ax, kx = fig.subplots(2, 1)
    if results:
        t = results[0].trace.t
        ax.plot(t, results[0].run.setpoints(t)[:, 0], 'k--', lw=1, label='q_d')
    for r in results:
        tr = r.trace
        line, = ax.plot(tr.t, tr.q[:, 0], lw=1, label=f'K_d {_k(r)}')
        kx.plot(tr.t, tr.stiffness[:, 0], lw=1, color=line.get_color())
        kx.plot(tr.t, r.run.stiffness_requested(tr.t)[:, 0], '--', lw=0.8,
                color=line.get_color())
    _label(ax, 0, 'joint position under a load torque')
    _label(kx, 1, 'real-time stiffness K (dashed: K_d)')
    _finish(ax, 'q [rad]')
    _finish(kx, 'K [N m/rad]')
    ax.legend(fontsize=7)


def draw_decoupled(fig, results):
    axes = fig.subplots(3, 2)
    for col, kwave in enumerate(('square', 'sine')):
        rs = [r for r in results if r.run.inputs['stiffness_waveform'] == kwave]
        inputs, kx, qx = axes[0][col], axes[1][col], axes[2][col]
        twin = inputs.twinx()
        for r in rs:
            tr = r.trace
            qwave = r.run.inputs['waveform']
            line, = inputs.plot(tr.t, r.run.setpoints(tr.t)[:, 0], lw=1, label=f'q_d {qwave}')
            c = line.get_color()
            kx.plot(tr.t, tr.stiffness[:, 0], lw=1, color=c, label=f'K (q_d {qwave})')
            kx.plot(tr.t, tr.stiffness_used[:, 0], ':', lw=1, color=c)
            qx.plot(tr.t, tr.q[:, 0], lw=1, color=c, label=f'q (q_d {qwave})')
            qx.plot(tr.t, r.run.setpoints(tr.t)[:, 0], '--', lw=0.8, color=c)
        if rs:
            tr = rs[0].trace
            twin.plot(tr.t, rs[0].run.stiffness_requested(tr.t)[:, 0], 'k', lw=1.2,
                      label=f'K_d {kwave}')
            kx.plot(tr.t, rs[0].run.stiffness_requested(tr.t)[:, 0], 'k--', lw=0.8,
                    label='K_d')
        twin.set_ylabel('K_d [N m/rad]', fontsize=8)
        twin.tick_params(labelsize=7)
        _label(inputs, col, f'inputs, K_d {kwave} 4 +- 3 N m/rad')
        _label(kx, 2 + col, 'real-time stiffness (dotted: K used)')
        _label(qx, 4 + col, 'real-time position (dashed: q_d)')
        _finish(inputs, 'q_d [rad]')
        _finish(kx, 'K [N m/rad]')
        _finish(qx, 'q [rad]')
        if rs:
            inputs.legend(fontsize=7, loc='upper left')
            twin.legend(fontsize=7, loc='upper right')
            kx.legend(fontsize=6)


def draw_stiffness_staircase(fig, results):
    axes = fig.subplots(2, 1)
    for i, (ax, part) in enumerate(zip(axes, ('ramp', 'stages'))):
        rs = [r for r in results if r.run.inputs['waveform'] == part]
        if not rs:
            continue
        r = rs[0]
        tr = r.trace
        ax.plot(tr.t, r.run.stiffness_requested(tr.t)[:, 0], 'k--', lw=1, label='K_d')
        ax.plot(tr.t, tr.stiffness_used[:, 0], ':', lw=1, label='K used (decoupler)')
        ax.plot(tr.t, tr.stiffness[:, 0], lw=1.2, label='K actual')
        twin = ax.twinx()
        twin.plot(tr.t, tr.tension[:, 0], lw=0.8, color='tab:red', label='F shoulder_m1')
        twin.plot(tr.t, tr.tension[:, 1], '--', lw=0.8, color='tab:purple',
                  label='F shoulder_m2')
        twin.set_ylabel('tension [N]', fontsize=8)
        twin.tick_params(labelsize=7)
        _label(ax, i, 'slow ramp to 8 N m/rad and back' if part == 'ramp'
               else '8 stages of 5 s')
        _finish(ax, 'K [N m/rad]')
        ax.legend(fontsize=7, loc='upper left')
        twin.legend(fontsize=7, loc='upper right')


def draw_position_accuracy(fig, results):
    grid = fig.subplots(2, 2)
    variants = sorted({r.run.inputs['controller'] for r in results},
                      key=lambda v: v != 'suite')
    for col, variant in enumerate(variants[:2]):
        ax = grid[0][col]
        rs = [r for r in results if r.run.inputs['controller'] == variant]
        if rs:
            t = rs[0].trace.t
            ax.plot(t, rs[0].run.setpoints(t)[:, 0], 'k--', lw=1, label='q_d')
        for r in rs:
            ax.plot(r.trace.t, r.trace.q[:, 0], lw=1, label=f'K {_k(r)}')
        _label(ax, col, f'position step, controller: {variant}')
        _finish(ax, 'q [rad]')
        ax.legend(fontsize=6, ncol=2)
    err = grid[1][0]
    for r in results:
        if r.run.inputs['controller'] == variants[0]:
            err.plot(r.trace.t, r.run.setpoints(r.trace.t)[:, 0] - r.trace.q[:, 0], lw=1,
                     label=f'K {r.run.inputs["stiffness"]:g}')
    _label(err, 2, f'error q_d - q ({variants[0]})')
    _finish(err, 'error [rad]')
    bars = grid[1][1]
    for variant, marker in zip(variants, 'os'):
        rs = [r for r in results if r.run.inputs['controller'] == variant]
        bars.plot([r.run.inputs['stiffness'] for r in rs],
                  [100 * r.metrics['relative_error'] for r in rs], marker=marker, lw=1,
                  label=variant)
    bars.axhline(10.0, color='k', ls=':', lw=1, label='10 % (paper)')
    bars.set_ylim(bottom=0.0)
    _label(bars, 3, 'steady error per requested stiffness')
    _finish(bars, '|q_d - q| / q_d [%]', 'K_d [N m/rad]')
    bars.legend(fontsize=7)


def draw_impact_load(fig, results):
    ks = sorted({r.run.inputs['stiffness'] for r in results})
    axes = np.atleast_1d(fig.subplots(1, len(ks), sharey=True))
    for i, (ax, k) in enumerate(zip(axes, ks)):
        rs = [r for r in results if r.run.inputs['stiffness'] == k]
        for r in rs:
            ax.plot(r.trace.t, r.trace.q[:, 0] - r.run.start[0], lw=1,
                    label=f'{r.run.inputs["mass"]:g} kg')
        used = rs[0].metrics['stiffness_used'] if rs else k
        _label(ax, i, f'K_d {k:g}' + (f' (used {used:.2f})' if abs(used - k) > 0.01 else '')
               + ' N m/rad')
        _finish(ax, 'q - 80 deg [rad]' if i == 0 else '')
        ax.legend(fontsize=7)


def draw_collision(fig, results):
    starts = sorted({r.run.inputs['start_angle'] for r in results})
    axes = np.atleast_1d(fig.subplots(1, len(starts), sharey=True))
    for i, (ax, start) in enumerate(zip(axes, starts)):
        for r in (r for r in results if r.run.inputs['start_angle'] == start):
            t0 = r.metrics.get('contact_time')
            t0 = 0.0 if t0 is None else t0
            # each 2 ms step's largest force at its sub-step ends, drawn over its step
            ax.plot(1e3 * (r.trace.t - t0), r.trace.contact_force, lw=1, drawstyle='steps-pre',
                    label=f'K {_k(r)}: peak {r.metrics["peak_contact_force"]:.0f} N, '
                          f'{1e3 * r.metrics["contact_duration"]:.1f} ms')
        ax.set_xlim(-5.0, 20.0)
        _label(ax, i, f'start at {math.degrees(start):.0f} deg')
        _finish(ax, 'contact force [N]' if i == 0 else '', 't from first contact [ms]')
        ax.legend(fontsize=7)


LAYOUT = {  # figure size [in] per scenario
    'position_tracking': (10, 6.5), 'stiffness_tracking': (8, 6.5), 'decoupled': (10, 8),
    'stiffness_staircase': (9, 6.5), 'position_accuracy': (10, 7), 'impact_load': (12, 3.8),
    'collision': (9, 3.8),
}


def save_figure(module, results, path, mode='headless'):
    """Draw ``module``'s figure for ``results`` and write it to ``path`` (PNG)."""
    fig = plt.figure(figsize=LAYOUT.get(module.NAME, (9, 6)), layout='constrained')
    globals()[f'draw_{module.NAME}'](fig, results)
    fig.suptitle(f'{module.TITLE} (paper {module.FIGURE}; {mode})', fontsize=10)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
