"""Figures of walks and of the paper's experiment (Fig. 3, Fig. 4). Headless (Agg).

Every figure takes a ``title`` naming what ran (controller, payload, physics); the
experiment commands pass it. Conventions: a window is a band, not two lines; a
touchdown is a marker (green inside the window, red outside); limits are dashed red,
the side of a limit that violates it shaded red; legends sit outside the data. Where a
run went wrong (:func:`failure_events`: the first tick of each violated constraint, the
early end) a red line, a marker and a text say what happened (artists with the gid
:data:`FAILURE_GID`). A value beyond the axes (a touchdown force spike) is a marker
on the axes' edge with the value written beside it (gid :data:`CLIPPED_GID`).

The ``*_figure`` functions return the figure (tests, notebooks); ``plot_*`` save it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from agents.experiments.runner import RunLog  # noqa: E402
from stepstone_gym import robot  # noqa: E402
from stepstone_gym.constraints import NORMAL_FORCE_RATIO  # noqa: E402
from stepstone_gym.envs.config import EnvConfig  # noqa: E402
from stepstone_gym.footstep import footstep_barriers  # noqa: E402
from stepstone_gym.model import GRAVITY  # noqa: E402

JOINT_LABELS = ("left hip", "left knee", "right hip", "right knee")
GAMMA1 = 100.0  # 1/s, the ECBF pole of B = h_dot + gamma1 h (the controllers' default)
SATURATION_TOL = 1e-6  # N m: a torque this close to 150 N m counts as saturated
FRICTION = EnvConfig.friction  # the environment's default k_f; the log does not carry it
FAILURE_GID = "failure"
CLIPPED_GID = "clipped"
FAILURE_COLOR = "crimson"
EVENT_BOX = {"fc": "white", "ec": FAILURE_COLOR, "lw": 0.6, "alpha": 0.9}
VIOLATING = {"color": "tab:red", "alpha": 0.08, "lw": 0}  # the shaded violating side
# The normal-force axis ends at this many times the weight (the force's mean over a
# periodic stride is the weight): the stance force shows, the touchdown spikes are cut.
N_TOP = 2.0
RATIO_TOP = 1.3  # the friction-ratio axis ends at this many times k_f
SPIKE_GAP = 0.05  # s: clipped ticks closer than this are one spike, annotated once


@dataclass(frozen=True)
class Event:
    """Where a run went wrong.

    Attributes:
        tick: index into the log's per-tick arrays.
        text: what happened there, e.g. "normal force violated (3 ticks)", "ended: fall".
    """

    tick: int
    text: str  # one line per thing that happened


def failure_events(log: RunLog) -> list[Event]:
    """The first tick of each violated constraint and the early end, in time order.

    Texts of one tick are joined, one a line (a landing outside the window is a
    footstep violation and the "missed_stone" end at once).
    """
    texts: dict[int, list[str]] = {}
    for name, ticks in log.violations.items():
        n = int(ticks.sum())
        if n:
            texts.setdefault(int(np.argmax(ticks)), []).append(
                f"{name.replace('_', ' ')} violated" + (f" ({_ticks(n)})" if n > 1 else ""))
    if not log.success and len(log.t):
        end = (log.termination or "timeout").replace("_", " ")
        texts.setdefault(len(log.t) - 1, []).append(f"ended: {end}")
    return [Event(tick, "\n".join(lines)) for tick, lines in sorted(texts.items())]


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
    span = f"the last {last_steps} steps" if idx.max(initial=0) >= last_steps else "all steps"
    return [_save(joints_figure(log, sel, f"joint angles and rates, {span}\n{title}"),
                  out / "joint_angles.png"),
            plot_torques(log, out / "torques.png", title, sel),
            plot_contact(log, out / "contact_forces.png", title),
            _save(swing_path_figure(log, title), out / "foot_trajectory.png")]


def joints_figure(log: RunLog, ticks: np.ndarray, title: str) -> Figure:
    """Joint angles (torso pitch dashed) and rates of the ``ticks`` (a boolean mask)."""
    t = log.t[ticks]
    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True, layout="constrained")
    for k, name in enumerate(JOINT_LABELS):
        ax[0].plot(t, log.q[ticks, 3 + k], label=name)
        ax[1].plot(t, log.qd[ticks, 3 + k], label=name)
    ax[0].plot(t, log.q[ticks, robot.PITCH], "k--", label="torso pitch")
    ax[0].set_ylabel("angle (rad)")
    _legend_right(ax[0])
    ax[1].set(ylabel="rate (rad/s)", xlabel="time (s)")
    _mark_events(ax, log, ticks)
    fig.suptitle(title, fontsize=10)
    return fig


def swing_path_figure(log: RunLog, title: str = "") -> Figure:
    """The swing foot's (l_f, h_f), one line per step; where the run went wrong marked."""
    fig, ax = plt.subplots(figsize=(9, 4.4), layout="constrained")
    idx = log.step_index
    for n, k in enumerate(np.unique(idx)):  # one line per step: no jump at relabeling
        ax.plot(log.swing[idx == k, 0], log.swing[idx == k, 1], lw=0.8, color="tab:blue",
                label="" if n else "swing foot, one line per step")
    for ev in failure_events(log):
        _point_event(ax, *log.swing[ev.tick], ev.text, where=(0.5, 0.08))
    ax.set(xlabel="l_f: swing foot ahead of stance foot (m)",
           ylabel="h_f: swing foot height (m)")
    _legend_right(ax)
    ax.set_title(f"swing-foot path, every step\n{title}", fontsize=10)
    return fig


def plot_torques(log: RunLog, path: Path, title: str = "",
                 ticks: np.ndarray | None = None) -> Path:
    """Save :func:`torques_figure` to ``path`` (PNG); returns the path."""
    return _save(torques_figure(log, title, ticks), path)


def torques_figure(log: RunLog, title: str = "", ticks: np.ndarray | None = None) -> Figure:
    """One panel per joint, the +-150 N m limits dashed, saturated ticks marked.

    Args:
        log: the run.
        title: what ran.
        ticks: boolean mask of the ticks to show (default all).
    """
    sel = np.ones(len(log.t), bool) if ticks is None else ticks
    t, u = log.t[sel], log.u[sel]
    saturated = np.abs(u) >= robot.U_MAX - SATURATION_TOL
    fig, axes = plt.subplots(4, 1, figsize=(10, 7.5), sharex=True, layout="constrained")
    for k, (ax, name) in enumerate(zip(axes, JOINT_LABELS, strict=True)):
        ax.plot(t, u[:, k], lw=0.9, color="tab:blue", label="torque")
        ax.plot(t[saturated[:, k]], u[saturated[:, k], k], "o", ms=2, color="tab:red",
                label=f"at the limit\n({_ticks(int(saturated[:, k].sum()))}, "
                      f"{saturated[:, k].mean():.1%})")
        for limit in (robot.U_MAX, -robot.U_MAX):
            ax.axhline(limit, color="r", lw=0.8, ls="--")
        ax.set_ylim(-1.15 * robot.U_MAX, 1.15 * robot.U_MAX)
        ax.set_ylabel(f"{name}\n(N m)", fontsize=9)
        _legend_right(ax)
    axes[-1].set_xlabel("time (s)")
    _mark_events(axes, log, sel)
    fig.suptitle(f"applied torques, limits +-{robot.U_MAX:g} N m\n{title}", fontsize=10)
    return fig


def plot_contact(log: RunLog, path: Path, title: str = "",
                 gait_choices: Sequence[int] | None = None) -> Path:
    """Save :func:`contact_figure` to ``path`` (PNG); returns the path."""
    return _save(contact_figure(log, title, gait_choices), path)


def contact_figure(log: RunLog, title: str = "",
                   gait_choices: Sequence[int] | None = None) -> Figure:
    """N and |F/N| against their limits (paper Fig. 4), with the QP's status below.

    ``m`` in ``0.1 m g`` is the true mass. The force axes show the margins to the
    limits: the touchdown spikes above them are cut and their peaks written at the
    edge; the violating ticks are crosses. The bottom panel marks the ticks where the
    controller's or the filter's QP needed slack and, for the gait library, the gait
    chosen at each step.
    """
    floor = NORMAL_FORCE_RATIO * log.mass * GRAVITY
    N, F = log.contact[:, 1], log.contact[:, 0]
    ratio = np.divide(np.abs(F), N, out=np.full_like(N, np.nan), where=N > 0)
    fig, ax = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True, layout="constrained",
                           gridspec_kw={"height_ratios": [3, 3, 1]})
    n_top = N_TOP * log.mass * GRAVITY
    ax[0].set_ylim(min(0.0, 1.1 * np.min(N, initial=0.0)), n_top)
    ax[0].axhspan(ax[0].get_ylim()[0], floor, **VIOLATING)
    ax[0].plot(log.t, N, lw=0.9, label="N")
    ax[0].axhline(floor, color="r", ls="--",
                  label=f"floor {NORMAL_FORCE_RATIO:g} m g = {floor:.0f} N")
    _mark_clipped(ax[0], log.t, N, n_top, "{:.0f} N")
    ax[0].set_ylabel("normal force N (N)")
    ax[0].set_title("(a) normal force against its floor", fontsize=9, loc="left")
    r_top = RATIO_TOP * FRICTION
    ax[1].set_ylim(0.0, r_top)
    ax[1].axhspan(FRICTION, r_top, **VIOLATING)
    ax[1].plot(log.t, ratio, lw=0.9, label="|F_t / F_n|")
    ax[1].axhline(FRICTION, color="r", ls="--", label=f"friction k_f = {FRICTION:g}")
    _mark_clipped(ax[1], log.t, ratio, r_top, "{:.2f}")
    ax[1].set_ylabel("|F_t / F_n|")
    ax[1].set_title("(b) friction ratio against the coefficient", fontsize=9, loc="left")
    relaxed = log.relaxed if log.relaxed is not None else np.zeros(len(log.t), bool)
    ax[2].vlines(log.t[relaxed], 0, 1, color="tab:orange", lw=1,
                 label=f"QP relaxed\n({_ticks(int(relaxed.sum()))})")
    if gait_choices is not None:
        starts = [log.t[log.step_index == k][0] for k in range(len(gait_choices))
                  if np.any(log.step_index == k)]
        for start, gait in zip(starts, gait_choices, strict=False):
            ax[2].text(start, 0.5, f"g{gait}", fontsize=7, va="center")
    ax[2].set(yticks=[], xlabel="time (s)", ylim=(0, 1))
    ax[2].set_ylabel("gait,\nQP", fontsize=8)
    for panel, name, values, top in ((ax[0], "normal_force", N, n_top),
                                     (ax[1], "friction", ratio, r_top)):
        broken = log.violations.get(name, np.zeros(len(log.t), bool)) & np.isfinite(values)
        if broken.any():  # (an empty unclipped line breaks the constrained layout)
            panel.plot(log.t[broken], np.minimum(values[broken], top), "X", ms=8, clip_on=False,
                       color=FAILURE_COLOR, gid=FAILURE_GID,
                       label=f"violated ({_ticks(int(broken.sum()))})")
    for a in ax:
        _legend_right(a)
    _mark_events(ax, log)
    fig.suptitle(f"contact constraints on the true robot\n{title}", fontsize=10)
    return fig


def plot_stones(log: RunLog, path: Path, title: str = "") -> Path:
    """Save :func:`stones_figure` to ``path`` (PNG); returns the path."""
    return _save(stones_figure(log, title), path)


def stones_figure(log: RunLog, title: str = "") -> Figure:
    """Swing foot against the moving window, one panel per step (paper Fig. 3).

    Top of each panel: ``l_f`` (blue) over the whole step and the window as a band;
    the touchdown is a marker, green inside the window and red outside, its margin in
    the panel's title. Bottom: the footstep barriers ``h1, h2`` (paper eq. 40) and
    ``B = h_dot + gamma1 h`` (eq. 41, ``h_dot`` by finite differences of the logged
    ``h``). Where the run went wrong is marked on ``l_f``; one legend below the panels.
    """
    idx = log.step_index
    n = int(idx.max()) + 1 if len(idx) else 1
    cols = min(5, n)
    rows = int(np.ceil(n / cols))
    # Never narrower than the title and the legend need (a run that fails in step 1).
    fig, axes = plt.subplots(2 * rows, cols, figsize=(max(3.3 * cols, 8.0), 4.4 * rows + 1.0),
                             squeeze=False, sharey="row", layout="constrained",
                             gridspec_kw={"height_ratios": [3, 2] * rows})
    landings = {td.index: td for td in log.touchdowns}
    events = failure_events(log)
    barriers = np.array([footstep_barriers(p[0], p[1], w[0], w[1]) for p, w in
                         zip(log.swing.tolist(), log.windows.tolist(), strict=True)])
    # One vertical range for every step's barriers (the rows share it), always showing
    # a strip of the violating side.
    b_range = (min(-0.05, 1.1 * barriers.min(initial=0.0)), 1.05 * barriers.max(initial=0.2))
    for k in range(n):
        top, bottom = axes[2 * (k // cols)][k % cols], axes[2 * (k // cols) + 1][k % cols]
        sel = idx == k
        tau, l_f, win = log.tau[sel], log.swing[sel, 0], log.windows[sel]
        top.fill_between(tau, win[:, 0], win[:, 1], color="tab:orange", alpha=0.35,
                         lw=0, label="stone window [l_min, l_max]")
        top.plot(tau, l_f, color="tab:blue", lw=1.6, label="l_f: swing foot ahead")
        if k in landings:
            td = landings[k]
            inside = td.margin >= 0.0
            colour = "tab:green" if inside else "tab:red"
            top.plot(tau[-1], td.landing, "o", ms=6, color=colour, zorder=3,
                     label=f"landing {'inside' if inside else 'outside'} the window")
            top.set_title(f"step {k + 1}: margin {1000 * td.margin:+.1f} mm", fontsize=9,
                          color="black" if inside else colour)
        else:
            top.set_title(f"step {k + 1}: no landing", fontsize=9, color=FAILURE_COLOR)
        # Bottom right, stacked upwards: below the rising l_f, away from the window.
        for j, ev in enumerate(ev for ev in events if idx[ev.tick] == k):
            _point_event(top, log.tau[ev.tick], log.swing[ev.tick, 0], ev.text,
                         where=(0.97, 0.05 + 0.25 * j))
        if len(tau) > 1:
            h = barriers[sel]
            B = np.gradient(h, tau, axis=0) + GAMMA1 * h
            bottom.plot(tau, h[:, 0], lw=1, color="tab:purple", label="h1 (eq. 40)")
            bottom.plot(tau, h[:, 1], lw=1, color="tab:brown", label="h2 (eq. 40)")
            bottom.plot(tau, np.minimum(B[:, 0], B[:, 1]) / GAMMA1, lw=0.8, ls="--",
                        color="0.3", label="min(B1, B2) / gamma1 (eq. 41)")
            bottom.axhline(0.0, color="r", lw=0.6)
            bottom.axhspan(b_range[0], 0.0, **VIOLATING)
            bottom.set_ylim(*b_range)
            bottom.set_title(f"min(h1, h2) {1000 * h.min():.1f} mm", fontsize=8,
                             color="black" if h.min() >= 0.0 else FAILURE_COLOR)
        bottom.set_xlabel("tau (s)", fontsize=8)
        if k % cols == 0:
            top.set_ylabel("l_f (m)", fontsize=8)
            bottom.set_ylabel("barriers (m)", fontsize=8)
    for k in range(n, rows * cols):
        axes[2 * (k // cols)][k % cols].axis("off")
        axes[2 * (k // cols) + 1][k % cols].axis("off")
    handles = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    fig.legend(handles.values(), handles.keys(), loc="outside lower center",
               ncol=min(4 if cols > 2 else 2, len(handles)), fontsize=8)
    fig.suptitle(f"swing foot and moving stones (paper Fig. 3)\n{title}", fontsize=10)
    return fig


def _mark_clipped(ax: Axes, t: np.ndarray, x: np.ndarray, top: float, fmt: str) -> None:
    """A marker on the top edge over each spike above ``top``, its peak written beside it.

    Ticks above ``top`` less than :data:`SPIKE_GAP` apart are one spike (a touchdown's
    chatter is one).
    """
    above = np.flatnonzero(np.nan_to_num(x, nan=-np.inf) > top)
    for spike in np.split(above, np.flatnonzero(np.diff(t[above]) > SPIKE_GAP) + 1):
        if not len(spike):
            continue
        peak = spike[np.argmax(x[spike])]
        ax.plot(t[peak], top, "^", ms=5, color="tab:blue", clip_on=False, gid=CLIPPED_GID)
        # Upright, inside the axes, right of the spike: clear of its neighbours and of
        # the panel's title.
        ax.annotate(fmt.format(x[peak]), (t[peak], top), xytext=(3, -6),
                    textcoords="offset points", ha="left", va="top", fontsize=7,
                    rotation=90, color="tab:blue", gid=CLIPPED_GID,
                    bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 0.5})


def _mark_events(axes: Sequence[Axes], log: RunLog, ticks: np.ndarray | None = None) -> None:
    """A red line through ``axes`` at each of :func:`failure_events` within ``ticks``.

    The first axes also gets the event's text below its top edge, on the side of the
    line facing the middle of the axes.
    """
    shown = np.ones(len(log.t), bool) if ticks is None else ticks
    if not shown.any():
        return
    lo, hi = log.t[shown][0], log.t[shown][-1]
    for ev in failure_events(log):
        if not shown[ev.tick]:
            continue
        x = log.t[ev.tick]
        for ax in axes:
            ax.axvline(x, color=FAILURE_COLOR, lw=1.2, ls="-.", gid=FAILURE_GID)
        right = x > lo + 0.5 * (hi - lo)
        axes[0].annotate(ev.text, (x, 1.0), xycoords=axes[0].get_xaxis_transform(),
                         xytext=(-6 if right else 6, -6), textcoords="offset points",
                         ha="right" if right else "left", va="top", fontsize=8,
                         color=FAILURE_COLOR, gid=FAILURE_GID, bbox=EVENT_BOX)


def _point_event(ax: Axes, x: float, y: float, text: str,
                 where: tuple[float, float]) -> None:
    """A red cross at (x, y); ``text`` at ``where`` (axes fraction), an arrow to the cross.

    ``where``'s horizontal fraction also sets the text's alignment (left, centre,
    right third), so that the text stays inside the axes.
    """
    ax.plot(x, y, "X", ms=9, color=FAILURE_COLOR, zorder=4, gid=FAILURE_GID,
            label="where the run went wrong")
    ha = "left" if where[0] < 1 / 3 else "right" if where[0] > 2 / 3 else "center"
    ax.annotate(text, (x, y), xytext=where, textcoords="axes fraction", ha=ha,
                va="bottom", fontsize=7, color=FAILURE_COLOR, gid=FAILURE_GID, bbox=EVENT_BOX,
                arrowprops={"arrowstyle": "->", "color": FAILURE_COLOR, "lw": 0.8})


def _ticks(n: int) -> str:
    return f"{n} tick" if n == 1 else f"{n} ticks"


def _legend_right(ax: Axes) -> None:
    """The axes' legend outside it, on the right (never over the data)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)


def _save(fig: Figure, path: Path) -> Path:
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
    fig, axes = plt.subplots(1, 5, figsize=(18, 3.6), layout="constrained")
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
