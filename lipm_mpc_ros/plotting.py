"""Figure of one walk: top view of the feet with the CoM, ZMP and feet paths, x(t), y(t), and the feet's height.

Shared by the offline simulator (``simulate --plot``) and the ROS demo. It
draws with matplotlib's Agg canvas directly (no pyplot, no display, no global
backend switch), so it is safe to call from any thread or process.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from .footsteps import FootstepPlan
from .support_polygon import double_support, sole
from .timeline import FootGeometry, Timeline

#: Colours of the feet, the CoM and the ZMP.
FOOT_COLOURS = {"left": "tab:blue", "right": "tab:red"}
COM_COLOUR = "tab:green"
ZMP_COLOUR = "tab:orange"
REFERENCE_COLOUR = "0.35"
SUPPORT_COLOUR = "tab:purple"
#: How far (m) beyond the feet's extent the paths may go before the view stops following them.
VIEW_REACH = 1.0


def _support_extents(plan: FootstepPlan, geometry: FootGeometry, time: np.ndarray) -> np.ndarray | None:
    """Axis-aligned extent (n, 2 axes, low/high) of the support polygon at each time, if known."""
    try:
        timeline = Timeline.from_plan(plan, geometry, 1.0)  # polygons do not depend on omega
    except ValueError:
        return None
    boxes = np.array([[p.vertices.min(axis=0), p.vertices.max(axis=0)] if p is not None
                      else [[np.nan, np.nan], [np.nan, np.nan]] for p in timeline.polygons])  # (k, 2, 2)
    index = timeline.phase_index(time)
    return np.transpose(boxes[index], (0, 2, 1))  # (n, axis, low/high)


def _points(values, name: str, n: int) -> np.ndarray:
    """``values`` as an (n, 2) array of x, y (extra columns, e.g. a z, are left out)."""
    array = np.asarray(values, dtype=float)
    if array.ndim != 2 or array.shape[0] != n or array.shape[1] < 2:
        raise ValueError(f"plot_walk: {name} must have shape ({n}, 2), got {array.shape}")
    return array[:, :2]


def _view(feet: np.ndarray, com: np.ndarray, zmp: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Top-view limits: the feet and the paths, unless the paths run far off (a diverged walk)."""
    low, high = feet.min(axis=0), feet.max(axis=0)
    reach = VIEW_REACH + 0.5 * float(np.max(high - low))
    paths = np.vstack([com, zmp])
    finite = paths[np.all(np.isfinite(paths), axis=1)]
    near = finite[np.all((finite > low - reach) & (finite < high + reach), axis=1)]
    diverged = len(near) < len(paths)
    if len(near):
        low, high = np.minimum(low, near.min(axis=0)), np.maximum(high, near.max(axis=0))
    pad = 0.05 * float(np.max(high - low)) + 0.05
    return low - pad, high + pad, diverged


def plot_walk(path, plan: FootstepPlan, geometry: FootGeometry, time, com, zmp, title: str = "",
              zmp_reference=None, feet=None) -> None:
    """Save a PNG of a walk.

    Args:
        path: Output PNG file.
        plan: The footstep plan walked (touchdown times in the same clock as ``time``).
        geometry: Sole size and double-support duration (``timeline.FootGeometry``).
        time: (n,) times in s.
        com: (n, 2) CoM positions in m, world frame.
        zmp: (n, 2) ZMP positions in m.
        title: Figure title.
        zmp_reference: Optional (n, 2) ZMP reference in m, drawn dashed.
        feet: Optional (n, 2, 4) left and right foot references x, y, z (m), yaw (rad)
            (:meth:`swing_foot.FeetTrajectory.poses`): their paths in the top view, their
            height in a third panel over time.
    """
    time = np.asarray(time, dtype=float).reshape(-1)
    com, zmp = _points(com, "com", len(time)), _points(zmp, "zmp", len(time))
    reference = None if zmp_reference is None else _points(zmp_reference, "zmp_reference", len(time))
    if feet is not None:
        feet = np.asarray(feet, dtype=float)
        if feet.shape != (len(time), 2, 4):
            raise ValueError(f"plot_walk: feet must have shape ({len(time)}, 2, 4), got {feet.shape}")

    steps = plan.steps
    soles = [sole(s.x, s.y, s.yaw, geometry.foot_length, geometry.foot_width) for s in steps]
    low, high, diverged = _view(np.vstack([p.vertices for p in soles]), com, zmp)
    span = high - low
    # A long, narrow walk gets a wider top view (its scale is set by the width).
    ratio = float(np.clip(span[0] / span[1] * 0.5, 1.0, 1.8))

    figure = Figure(figsize=(14.0, 7.0), dpi=100, layout="constrained")
    FigureCanvasAgg(figure)
    rows = 2 if feet is None else 3
    grid = figure.add_gridspec(rows, 2, width_ratios=(ratio, 1.0), height_ratios=(1.0,) * 2 + (0.7,) * (rows - 2))
    top = figure.add_subplot(grid[:, 0])
    axes_t = [figure.add_subplot(grid[0, 1]), None]
    axes_t[1] = figure.add_subplot(grid[1, 1], sharex=axes_t[0])
    height_axes = figure.add_subplot(grid[2, 1], sharex=axes_t[0]) if feet is not None else None

    # Top view: double-support polygons (light), soles, paths.
    hulls = [double_support(soles[0], soles[1])] + [double_support(soles[i - 1], soles[i])
                                                     for i in range(2, len(soles))]
    for k, hull in enumerate(hulls):
        top.add_patch(Polygon(hull.vertices, closed=True, facecolor=SUPPORT_COLOUR, alpha=0.08,
                              edgecolor="none", label="double-support polygon" if k == 0 else None))
    labelled = set()
    for i, (step, polygon) in enumerate(zip(steps, soles)):
        colour = FOOT_COLOURS.get(step.foot, "0.5")
        label = f"{step.foot} sole" if step.foot not in labelled else None
        labelled.add(step.foot)
        top.add_patch(Polygon(polygon.vertices, closed=True, facecolor=colour, alpha=0.18,
                              edgecolor=colour, linewidth=1.2, label=label))
        top.annotate(str(i), (step.x, step.y), ha="center", va="center", fontsize=7, color=colour)
    if reference is not None:
        top.plot(reference[:, 0], reference[:, 1], "--", color=REFERENCE_COLOUR, linewidth=1.0,
                 label="ZMP reference")
    if feet is not None:
        for side, foot in enumerate(("left", "right")):
            top.plot(feet[:, side, 0], feet[:, side, 1], color=FOOT_COLOURS[foot], linewidth=0.9,
                     alpha=0.8, label=f"{foot} foot path")
    top.plot(zmp[:, 0], zmp[:, 1], color=ZMP_COLOUR, linewidth=1.4, label="ZMP")
    top.plot(com[:, 0], com[:, 1], color=COM_COLOUR, linewidth=2.0, label="CoM")
    if len(com):
        top.plot(*com[0], "o", color=COM_COLOUR, markersize=6, label="CoM start")
        top.plot(*com[-1], "s", color=COM_COLOUR, markersize=6, label="CoM end")
    # Data limits from the view only (the equal aspect may still widen one axis).
    top.ignore_existing_data_limits = True
    top.update_datalim(np.array([low, high]))
    top.set_xmargin(0.0)
    top.set_ymargin(0.0)
    top.autoscale_view()
    top.set_aspect("equal", adjustable="datalim")
    if diverged:
        top.text(0.5, 0.02, "the CoM/ZMP paths leave the view (diverged walk)", transform=top.transAxes,
                 ha="center", va="bottom", fontsize=9, color="tab:red")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_title("Top view (world frame)")
    top.grid(True, linewidth=0.4, alpha=0.5)
    top.legend(loc="best", fontsize=8, framealpha=0.85)

    # x(t) and y(t), with the support polygon's extent along the axis.
    extents = _support_extents(plan, geometry, time) if len(time) else None
    touchdowns = [s.t for s in steps[2:] if len(time) and time[0] <= s.t <= time[-1]]
    for axis, (ax, name) in enumerate(zip(axes_t, ("x", "y"))):
        if extents is not None:
            ax.fill_between(time, extents[:, axis, 0], extents[:, axis, 1], color=SUPPORT_COLOUR,
                            alpha=0.15, linewidth=0, step="post", label="support polygon extent")
        for k, t in enumerate(touchdowns):
            ax.axvline(t, color="0.6", linewidth=0.6, linestyle=":", label="touchdown" if k == 0 else None)
        if reference is not None:
            ax.plot(time, reference[:, axis], "--", color=REFERENCE_COLOUR, linewidth=1.0, label="ZMP reference")
        ax.plot(time, zmp[:, axis], color=ZMP_COLOUR, linewidth=1.3, label="ZMP")
        ax.plot(time, com[:, axis], color=COM_COLOUR, linewidth=1.8, label="CoM")
        ax.set_ylabel(f"{name} [m]")
        if diverged:
            ax.set_ylim(low[axis], high[axis])
        ax.grid(True, linewidth=0.4, alpha=0.5)
    axes_t[0].set_title("CoM and ZMP over time")
    axes_t[0].legend(loc="best", fontsize=8, framealpha=0.85)
    axes_t[0].tick_params(labelbottom=False)
    if height_axes is None:
        axes_t[1].set_xlabel("t [s]")
    else:
        axes_t[1].tick_params(labelbottom=False)
        for t in touchdowns:
            height_axes.axvline(t, color="0.6", linewidth=0.6, linestyle=":")
        for side, foot in enumerate(("left", "right")):
            height_axes.plot(time, feet[:, side, 2] * 1e3, color=FOOT_COLOURS[foot], linewidth=1.4,
                             label=f"{foot} foot")
        height_axes.set_ylabel("foot z [mm]")
        height_axes.set_xlabel("t [s]")
        height_axes.set_title("Swing-foot height over time")
        height_axes.grid(True, linewidth=0.4, alpha=0.5)
        height_axes.legend(loc="upper right", fontsize=8, framealpha=0.85)
    if title:
        figure.suptitle(title)
    path = Path(path)
    figure.savefig(path, format="png")
