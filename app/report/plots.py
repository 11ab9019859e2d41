"""The report's figures, drawn with matplotlib's object API on the Agg canvas (no display, no pyplot state, so it
runs headless and from any thread). Each function writes one PNG and returns its path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap, LogNorm
from matplotlib.figure import Figure

from app.report.series import STATES, RunSeries
from core.scene import Scene

#: Figure resolution (dots per inch): 9-inch-wide figures come out about 1100 px wide.
DPI = 120
#: Colours as in the console (app.console.layers), as matplotlib hex strings.
ROBOT = "#f58214"
TARGET = "#d71e23"
TRUTH = "#781414"
CAMERA = "#2870dc"
OBSTACLE = "#3a3c44"
STATE_COLOURS = {"OK": "#2e7d32", "PREDICTED": "#f9a825", "SUSPECT": "#ef6c00", "LOST": "#c62828"}


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    return path


def trajectory_plot(series: RunSeries, scene: Scene, path: Path) -> Path:
    """The robot's path over the final κ field, with the obstacles of the last map, the stationary camera, the
    OK estimates and (in simulation) the person's true path."""
    g = scene.grid
    xmin, xmax, ymin, ymax = g.extent
    extent = (xmin, xmax, ymin, ymax)
    fig = Figure(figsize=(8.0, 8.0 * (ymax - ymin) / (xmax - xmin) + 0.6), layout="constrained")
    ax = fig.add_subplot()
    plan = series.plan
    if plan is not None:
        valid = plan.kappa_valid & np.isfinite(plan.kappa) & (plan.kappa > 0)
        if valid.any():
            kappa = np.ma.masked_where(~valid, plan.kappa)
            image = ax.imshow(kappa, origin="lower", extent=extent, cmap="viridis_r", interpolation="nearest",
                              norm=LogNorm(vmin=float(kappa.min()), vmax=float(kappa.max())))
            fig.colorbar(image, ax=ax, shrink=0.8, label="κ of the final plan (m²/rad², log scale; low is precise)")
    occupied = series.occupied if series.occupied is not None else scene.obstacle_mask()
    ax.imshow(np.ma.masked_where(~occupied, occupied.astype(float)), origin="lower", extent=extent,
              cmap=ListedColormap([OBSTACLE]), interpolation="nearest", vmin=0.0, vmax=1.0)
    ax.plot([], [], "s", color=OBSTACLE, label="obstacle (final map)")
    if series.has_truth:
        ax.plot(series.truth[:, 0], series.truth[:, 1], "--", color=TRUTH, lw=1.5, label="person, true path")
    ok = series.estimate_ok
    ax.plot(series.estimate[ok, 0], series.estimate[ok, 1], ".", color=TARGET, ms=3, alpha=0.6,
            label="estimate (OK fixes)")
    robot = series.robot
    ax.plot(robot[:, 0], robot[:, 1], "-", color=ROBOT, lw=2.2, label="robot path")
    if len(series):
        ax.plot(robot[0, 0], robot[0, 1], "o", color=ROBOT, mec="k", ms=9, label="robot start")
        ax.plot(robot[-1, 0], robot[-1, 1], "s", color=ROBOT, mec="k", ms=9, label="robot end")
    cx, cy = scene.camera.position
    ax.plot(cx, cy, "^", color=CAMERA, mec="k", ms=11, label="stationary camera")
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    note = "" if plan is not None else " (no plan was made)"
    ax.set_title(f"{scene.name}: robot path over the final κ field{note}")
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.08), ncol=3, fontsize=9, frameon=False)
    return _save(fig, path)


def timeline_plot(series: RunSeries, scene: Scene, path: Path) -> Path:
    """κ, V, speed and the target state over time."""
    fig = Figure(figsize=(9.0, 9.0), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True, height_ratios=(1.0, 1.0, 1.0, 0.7))
    t = series.t
    k_ax, v_ax, s_ax, state_ax = axes
    kappa = np.where(series.kappa > 0, series.kappa, np.nan)
    k_ax.plot(t, kappa, ".", color=TARGET, ms=2.5, label="κ of the cycle's fix")
    if np.isfinite(kappa).any():
        k_ax.set_yscale("log")
    k_ax.set_ylabel("κ (m²/rad²)")
    k_ax.set_title(f"{scene.name}: conditioning, potential, speed and target state")
    # In the final kappa descent (leaf 1κ, core.compose) V is kappa itself, so it jumps up to the kappa scale there.
    v_ax.plot(t, series.lyapunov, "-", color="#1f77b4", lw=1.2,
              label="V: φ of the running controller\n(κ in the final κ descent, 1κ)")
    v_ax.set_ylabel("V")
    s_ax.plot(t, series.speed, "-", color=ROBOT, lw=1.4,
              label="base (true)" if series.has_truth else "base (commanded, no ground truth)")
    s_ax.plot(t, series.command, "--", color="#555555", lw=0.9, label="command |v|")
    s_ax.set_ylabel("speed (m/s)")
    for state_index, state in enumerate(STATES):
        on = series.state == state_index
        state_ax.fill_between(t, 0, 1, where=on, step="post", color=STATE_COLOURS[state.value], label=state.value,
                              transform=state_ax.get_xaxis_transform())
    state_ax.set_yticks([])
    state_ax.set_ylabel("target")
    state_ax.set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, frameon=False)
    return _save(fig, path)


def errors_plot(series: RunSeries, scene: Scene, path: Path) -> Path:
    """The heading error of the estimate as each camera sees it and the triangulation error, against the
    simulation's ground truth (callers check ``series.has_truth`` first)."""
    fig = Figure(figsize=(9.0, 5.5), layout="constrained")
    h_ax, e_ax = fig.subplots(2, 1, sharex=True)
    t = series.t
    # The angle, at each camera, between its directions to the estimate and to the true person.
    h_ax.plot(t, np.degrees(series.heading_error_stationary), "-", color=CAMERA, lw=1.0,
              label="from the stationary camera")
    h_ax.plot(t, np.degrees(series.heading_error_mobile), "-", color=ROBOT, lw=1.0, label="from the robot camera")
    h_ax.set_ylabel("heading error of\nthe estimate (°)")
    h_ax.set_title(f"{scene.name}: errors against the simulation's ground truth")
    e_ax.plot(t, series.triangulation_error * 100.0, ".", color=TARGET, ms=2.5, label="|estimate − true| (OK fixes)")
    e_ax.set_ylabel("triangulation error (cm)")
    e_ax.set_xlabel("time (s)")
    for ax in (h_ax, e_ax):
        ax.grid(True, alpha=0.3)
        ax.set_ylim(bottom=0.0)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, frameon=False)
    return _save(fig, path)
