"""PNG plots of a recording in the style of the paper's Fig. 3 and Fig. 6.

Fig. 3 shows (a) the COM path of a circular serpenoid, (b) its top view and
(c) the joint torques; Fig. 6 the Cartesian path (above) and the joint
positions (below).  Ours: ``com_path.png`` (x-y path from /odom, one colour per
gait segment), ``joint_angles.png`` (one panel per joint, reference dashed,
measured solid), ``joint_torques.png`` and ``power.png`` (input power
sum_i tau_i*dphi_i with each segment's average, and the sim's mean friction
dissipation P_L where the bag has it).  Matplotlib's Agg backend:
no display needed.  Times are seconds from the first joint state.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DPI = 110


def _seconds(t_ns, t0_ns) -> np.ndarray:
    return (np.asarray(t_ns, dtype=np.int64) - t0_ns) * 1e-9


def _mark_segments(ax, results, t0_ns):
    """Dotted lines at the segment boundaries, shaded averaging windows."""
    for result in results[1:]:
        ax.axvline(_seconds(result.segment.start_ns, t0_ns), color='0.5', ls=':', lw=0.8)
    for result in results:
        figures = result.figures
        if figures.duration_s > 0:
            ax.axvspan(figures.window_start_s, figures.window_end_s, color='0.92', zorder=0)


def _save(fig, path: Path) -> None:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def plot_com_path(com, results, path: Path) -> None:
    """com: (t_ns (K,), COM m (K, 2)), from the odometry and the joint angles."""
    t_ns, xy = com
    fig, ax = plt.subplots(figsize=(6.5, 5.5), layout='constrained')
    colours = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for k, result in enumerate(results):
        seg = result.segment
        inside = (t_ns >= seg.start_ns) & (t_ns <= seg.end_ns)
        ax.plot(xy[inside, 0], xy[inside, 1], color=colours[k % len(colours)],
                label=f'segment {k}')
    ax.plot(*xy[0], 'ko', ms=5, label='start')
    ax.plot(*xy[-1], 'ks', ms=5, label='end')
    ax.set(xlabel='x [m]', ylabel='y [m]', title='COM path (odom frame)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(True, lw=0.4)
    ax.legend(fontsize='small')
    _save(fig, path)


def plot_joint_angles(series, results, t0_ns: int, path: Path) -> None:
    joints = series.joint_states
    t = _seconds(joints.t_ns, t0_ns)
    reference = None if series.reference is None else series.reference.at(joints.t_ns)
    n = len(joints.names)
    fig, axes = plt.subplots(n, 1, sharex=True, figsize=(9, 1.25 * n + 1.2),
                             layout='constrained', squeeze=False)
    for k, ax in enumerate(axes[:, 0]):
        ax.plot(t, joints.position[:, k], lw=1.0, label='measured')
        if reference is not None:
            ax.plot(t, reference[:, k], 'k--', lw=0.8, label='reference')
        ax.set_ylabel(f'{joints.names[k]}\n[rad]', fontsize='small')
        ax.grid(True, lw=0.4)
        _mark_segments(ax, results, t0_ns)
    axes[0, 0].legend(loc='upper right', fontsize='small', ncol=2)
    axes[0, 0].set_title('Joint angles: reference vs measured (grey: averaging windows)')
    axes[-1, 0].set_xlabel('time [s]')
    _save(fig, path)


def plot_joint_torques(series, results, t0_ns: int, path: Path) -> None:
    joints = series.joint_states
    fig, ax = plt.subplots(figsize=(9, 4.5), layout='constrained')
    t = _seconds(joints.t_ns, t0_ns)
    for k, name in enumerate(joints.names):
        ax.plot(t, joints.effort[:, k], lw=0.8, label=name)
    _mark_segments(ax, results, t0_ns)
    ax.set(xlabel='time [s]', ylabel='torque [N m]',
           title='Joint torques (grey: averaging windows)')
    ax.grid(True, lw=0.4)
    ax.legend(fontsize='x-small', ncol=4)
    _save(fig, path)


def plot_power(series, results, t0_ns: int, path: Path) -> None:
    joints = series.joint_states
    t = _seconds(joints.t_ns, t0_ns)
    # Instantaneous P_in for display only; the averages are the energy core's.
    power = np.sum(joints.effort * joints.velocity, axis=1)
    fig, ax = plt.subplots(figsize=(9, 4), layout='constrained')
    ax.plot(t, power, lw=0.8, label='P_in = sum tau_i dphi_i')
    labels = {'C3': 'segment average P_in', 'C2': 'segment average P_L (sim)'}
    for result in results:
        figures = result.figures
        # P_L dashed: in steady state it nearly equals P_in and would hide it.
        for value, colour, style in ((figures.power_in, 'C3', '-'),
                                     (result.losses.power_loss, 'C2', '--')):
            if figures.duration_s > 0 and np.isfinite(value):
                ax.hlines(value, figures.window_start_s, figures.window_end_s, colors=colour,
                          linestyles=style, lw=2, label=labels.pop(colour, None))
    _mark_segments(ax, results, t0_ns)
    ax.set(xlabel='time [s]', ylabel='power [W]',
           title='Mechanical input power (grey: averaging windows)')
    ax.grid(True, lw=0.4)
    ax.legend(fontsize='small')
    _save(fig, path)
