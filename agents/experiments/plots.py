"""Figures of walks and of the paper's experiment (Fig. 3, Fig. 4). Headless (Agg).

Every figure takes a ``title`` naming what ran (controller, payload, physics); the
experiment commands pass it. Conventions: a window is a band, not two lines; a
touchdown is a marker (green inside the window, red outside); limits are dashed red;
ticks where the QP needed slack are red marks on the time axis.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agents.experiments.runner import RunLog  # noqa: E402
from stepstone_gym import robot  # noqa: E402
from stepstone_gym.constraints import NORMAL_FORCE_RATIO  # noqa: E402
from stepstone_gym.footstep import footstep_barriers  # noqa: E402
from stepstone_gym.model import GRAVITY  # noqa: E402

JOINT_LABELS = ("left hip", "left knee", "right hip", "right knee")
GAMMA1 = 100.0  # 1/s, the ECBF pole of B = h_dot + gamma1 h (the controllers' default)
SATURATION_TOL = 1e-6  # N m: a torque this close to 150 N m counts as saturated


def run_title(controller: str, payload_kg: float, physics: str, extra: str = "") -> str:
    """The title line of a run's figures: what ran, on what."""
    text = f"{controller} controller, payload {payload_kg:g} kg, {physics} physics"
    return f"{text}, {extra}" if extra else text


def plot_walk(log: RunLog, out_dir: str | Path, title: str = "",
              last_steps: int = 4) -> list[Path]:
    """Joint angles and torques of the last steps, contact forces, swing-foot paths.

    Args:
        log: the walk.
        out_dir: folder of the PNG files.
        title: what ran (:func:`run_title`).
        last_steps: the time plots show the last this many steps (a long walk on one
            axis is unreadable); the swing-foot plot shows every step.

    Returns:
        The paths written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    idx = log.step_index
    sel = idx >= (idx.max() - last_steps + 1 if len(idx) else 0)
    t = log.t[sel]
    span = f"the last {last_steps} steps" if idx.max(initial=0) >= last_steps else "all steps"
    paths = []

    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for k, name in enumerate(JOINT_LABELS):
        ax[0].plot(t, log.q[sel, 3 + k], label=name)
        ax[1].plot(t, log.qd[sel, 3 + k], label=name)
    ax[0].plot(t, log.q[sel, robot.PITCH], "k--", label="torso pitch")
    ax[0].set_ylabel("angle (rad)")
    ax[0].legend(ncol=5, fontsize=8)
    ax[1].set(ylabel="rate (rad/s)", xlabel="time (s)")
    fig.suptitle(f"joint angles and rates, {span}\n{title}", fontsize=10)
    paths.append(_save(fig, out / "joint_angles.png"))

    paths.append(plot_torques(log, out / "torques.png", title, sel))
    paths.append(plot_contact(log, out / "contact_forces.png", title))

    fig, ax = plt.subplots(figsize=(9, 4))
    for k in np.unique(idx):  # one line per step: no jump across the relabeling
        ax.plot(log.swing[idx == k, 0], log.swing[idx == k, 1], lw=0.8, color="tab:blue")
    ax.set(xlabel="l_f: swing foot ahead of stance foot (m)",
           ylabel="h_f: swing foot height (m)")
    ax.set_title(f"swing-foot path, every step\n{title}", fontsize=10)
    paths.append(_save(fig, out / "foot_trajectory.png"))
    return paths


def plot_torques(log: RunLog, path: Path, title: str = "",
                 ticks: np.ndarray | None = None) -> Path:
    """One panel per joint, the +-150 N m limits dashed, saturated ticks marked.

    Args:
        log: the run.
        path: the PNG file.
        title: what ran.
        ticks: boolean mask of the ticks to show (default all).
    """
    sel = np.ones(len(log.t), bool) if ticks is None else ticks
    t, u = log.t[sel], log.u[sel]
    saturated = np.abs(u) >= robot.U_MAX - SATURATION_TOL
    fig, axes = plt.subplots(4, 1, figsize=(9, 7), sharex=True)
    for k, (ax, name) in enumerate(zip(axes, JOINT_LABELS, strict=True)):
        ax.plot(t, u[:, k], lw=0.9, color="tab:blue")
        ax.plot(t[saturated[:, k]], u[saturated[:, k], k], "o", ms=2, color="tab:red",
                label=f"at the limit ({saturated[:, k].mean():.0%} of ticks)")
        for limit in (robot.U_MAX, -robot.U_MAX):
            ax.axhline(limit, color="r", lw=0.8, ls="--")
        ax.set_ylabel(f"{name}\n(N m)", fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"applied torques, limits +-{robot.U_MAX:g} N m\n{title}", fontsize=10)
    return _save(fig, path)


def plot_contact(log: RunLog, path: Path, title: str = "",
                 gait_choices: Sequence[int] | None = None) -> Path:
    """N and |F/N| against their limits (paper Fig. 4), with the QP's status below.

    ``m`` in ``0.1 m g`` is the true mass. The bottom panel marks the ticks where the
    controller's or the filter's QP needed slack and, for the gait library, the gait
    chosen at each step.
    """
    mg = log.mass * GRAVITY
    N, F = log.contact[:, 1], log.contact[:, 0]
    ratio = np.divide(np.abs(F), N, out=np.full_like(N, np.nan), where=N > 0)
    fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True,
                           gridspec_kw={"height_ratios": [3, 3, 1]})
    ax[0].plot(log.t, N, lw=0.9, label="N")
    ax[0].axhline(NORMAL_FORCE_RATIO * mg, color="r", ls="--",
                  label=f"{NORMAL_FORCE_RATIO:g} m g = {NORMAL_FORCE_RATIO * mg:.0f} N")
    ax[0].set(ylabel="normal force N (N)", title="(a) vertical contact force")
    ax[0].legend(fontsize=8)
    ax[1].plot(log.t, ratio, lw=0.9, label="|F/N|")
    ax[1].axhline(0.8, color="r", ls="--", label="k_f = 0.8")
    ax[1].set(ylabel="|F/N|", title="(b) friction constraint")
    ax[1].legend(fontsize=8)
    relaxed = log.relaxed if log.relaxed is not None else np.zeros(len(log.t), bool)
    ax[2].vlines(log.t[relaxed], 0, 1, color="tab:red", lw=1,
                 label=f"QP relaxed ({int(relaxed.sum())} ticks)")
    if gait_choices is not None:
        starts = [log.t[log.step_index == k][0] for k in range(len(gait_choices))
                  if np.any(log.step_index == k)]
        for start, gait in zip(starts, gait_choices, strict=False):
            ax[2].text(start, 0.5, f"g{gait}", fontsize=7, va="center")
    ax[2].set(yticks=[], xlabel="time (s)", ylim=(0, 1))
    ax[2].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"contact constraints on the true robot\n{title}", fontsize=10)
    return _save(fig, path)


def plot_stones(log: RunLog, path: Path, title: str = "") -> Path:
    """Swing foot against the moving window, one zoomed panel per step (paper Fig. 3).

    Top of each panel: ``l_f`` (blue) and the window as a band; the touchdown is a
    marker, green inside the window and red outside; the vertical range is zoomed on
    the window so that a landing inside or outside can be read. Bottom: the footstep
    barriers ``h1, h2`` (paper eq. 40) and ``B = h_dot + gamma1 h`` (eq. 41, ``h_dot``
    by finite differences of the logged ``h``).
    """
    idx = log.step_index
    n = max(1, int(idx.max()) + 1 if len(idx) else 1)
    cols = min(5, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(2 * rows, cols, figsize=(3.2 * cols, 4.4 * rows), squeeze=False,
                             gridspec_kw={"height_ratios": [3, 2] * rows})
    landings = {td.index: td for td in log.touchdowns}
    for k in range(n):
        top, bottom = axes[2 * (k // cols)][k % cols], axes[2 * (k // cols) + 1][k % cols]
        sel = idx == k
        tau, l_f, win = log.tau[sel], log.swing[sel, 0], log.windows[sel]
        top.fill_between(tau, win[:, 0], win[:, 1], color="tab:orange", alpha=0.35,
                         label="window")
        top.plot(tau, l_f, color="tab:blue", lw=1.6, label="l_f")
        if k in landings:
            td = landings[k]
            top.plot(tau[-1], td.landing, "o", ms=6,
                     color="tab:green" if td.margin >= 0.0 else "tab:red",
                     label=f"landing, margin {1000 * td.margin:+.1f} mm")
            top.axvline(tau[-1], color="0.5", lw=0.6, ls=":")
        if len(win):
            top.set_ylim(win[:, 0].min() - 0.08, win[:, 1].max() + 0.04)
        top.set_title(f"step {k + 1}", fontsize=9)
        top.legend(fontsize=6, loc="lower right")
        if len(tau) > 1:
            h = np.array([footstep_barriers(p[0], p[1], w[0], w[1])
                          for p, w in zip(log.swing[sel].tolist(), win.tolist(), strict=True)])
            B = np.gradient(h, tau, axis=0) + GAMMA1 * h
            bottom.plot(tau, h[:, 0], lw=1, color="tab:purple", label="h1")
            bottom.plot(tau, h[:, 1], lw=1, color="tab:brown", label="h2")
            bottom.plot(tau, np.minimum(B[:, 0], B[:, 1]) / GAMMA1, lw=0.8, ls="--",
                        color="0.3", label="min(B1, B2) / gamma1")
            bottom.axhline(0.0, color="r", lw=0.6)
            bottom.set_ylim(-0.05, 0.2)
            bottom.legend(fontsize=6, loc="upper right")
        bottom.set_xlabel("tau (s)", fontsize=8)
        if k % cols == 0:
            top.set_ylabel("l_f (m)", fontsize=8)
            bottom.set_ylabel("barriers (m)", fontsize=8)
    for k in range(n, rows * cols):
        axes[2 * (k // cols)][k % cols].axis("off")
        axes[2 * (k // cols) + 1][k % cols].axis("off")
    fig.suptitle(f"swing foot and moving stones (paper Fig. 3)\n{title}", fontsize=10)
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_scenario_family(label: str, episodes: dict[str, list], step_length: float,
                         out_dir: str | Path) -> Path:
    """Histograms of one scenario family (``stepstone scenarios``): ``scenario_<label>.png``.

    Five panels: window centre and stone speed at the nominal touchdown (all stones),
    share of short stones and longest run of them (per episode), feasible share.

    Args:
        label: the family's name (e.g. "random-medium").
        episodes: the family's per-episode record (:func:`agents.cli.scenarios.survey`):
            ``centres_m`` and ``speeds_mps`` (lists of per-stone values, m and m/s),
            ``short_share``, ``longest_short_run``, ``feasible``.
        step_length: the env gait's step length, m (marked on the centres).
        out_dir: folder, created if missing.
    """
    from stepstone_gym.scenarios import HALF_WIDTH, PAPER_TOUCHDOWN_SPEED, SHORT_STEP

    centres = np.concatenate(episodes["centres_m"])
    speeds = np.concatenate(episodes["speeds_mps"])
    runs = np.asarray(episodes["longest_short_run"])
    feasible = np.asarray(episodes["feasible"], dtype=bool)
    n = len(feasible)
    fig, axes = plt.subplots(1, 5, figsize=(18, 3.4))
    ax = axes[0]
    ax.hist(centres, bins=30, color="tab:blue")
    ax.axvline(step_length, color="k", ls="--", label=f"gait step {step_length:.3f} m")
    ax.axvline(SHORT_STEP, color="tab:green", ls="--", label=f"shortest gait {SHORT_STEP} m")
    ax.axvline(step_length - HALF_WIDTH, color="tab:red", ls=":", label="short below")
    ax.set(xlabel="window centre at touchdown, m", ylabel="stones")
    ax.legend(fontsize=7)
    ax = axes[1]
    ax.hist(speeds, bins=30, color="tab:orange")
    ax.axvline(PAPER_TOUCHDOWN_SPEED, color="k", ls="--",
               label=f"paper's mean, {PAPER_TOUCHDOWN_SPEED} m/s")
    ax.set(xlabel="stone speed |dl/dtau| at touchdown, m/s", ylabel="stones")
    ax.legend(fontsize=7)
    ax = axes[2]
    ax.hist(episodes["short_share"], bins=np.linspace(0.0, 1.0, 12), color="tab:purple")
    ax.set(xlabel="share of short stones", ylabel="episodes")
    ax = axes[3]
    ax.hist(runs, bins=np.arange(runs.max() + 2) - 0.5, color="tab:brown")
    ax.set(xlabel="longest run of short stones", ylabel="episodes")
    ax = axes[4]
    ax.bar(["feasible", "infeasible"], [feasible.sum(), n - feasible.sum()],
           color=["tab:green", "tab:red"])
    ax.set(ylabel="episodes", title=f"feasible share {feasible.mean():.2f}")
    fig.suptitle(f"scenario {label}: {n} episodes")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return _save(fig, out / f"scenario_{label}.png")
