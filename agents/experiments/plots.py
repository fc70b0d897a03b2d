"""Figures of walks: joint angles, torques, contact forces, swing foot.

Also the paper's Fig. 3 / Fig. 4 for stepping stones. Headless (Agg backend).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agents.experiments.runner import RunLog  # noqa: E402
from stepstone_gym import robot  # noqa: E402
from stepstone_gym.model import GRAVITY  # noqa: E402

JOINT_LABELS = ("left hip", "left knee", "right hip", "right knee")


def plot_walk(log: RunLog, out_dir: str | Path) -> list[Path]:
    """Write joint angles, torques, contact forces and swing-foot plots; return paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tr = log
    t = tr.t
    paths = []

    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for k, name in enumerate(JOINT_LABELS):
        ax[0].plot(t, tr.q[:, 3 + k], label=name)
    ax[0].plot(t, tr.q[:, robot.PITCH], "k--", label="torso pitch")
    ax[0].set_ylabel("angle (rad)")
    ax[0].legend(ncol=3, fontsize=8)
    for k, name in enumerate(JOINT_LABELS):
        ax[1].plot(t, tr.qd[:, 3 + k], label=name)
    ax[1].set_ylabel("rate (rad/s)")
    ax[1].set_xlabel("time (s)")
    paths.append(_save(fig, out / "joint_angles.png"))

    fig, ax = plt.subplots(figsize=(9, 4))
    for k, name in enumerate(JOINT_LABELS):
        ax.plot(t, tr.u[:, k], label=name)
    ax.axhline(robot.U_MAX, color="r", lw=0.8, ls="--")
    ax.axhline(-robot.U_MAX, color="r", lw=0.8, ls="--")
    ax.set(xlabel="time (s)", ylabel="torque (N m)")
    ax.legend(ncol=4, fontsize=8)
    paths.append(_save(fig, out / "torques.png"))

    paths.append(plot_contact(log, out / "contact_forces.png"))

    fig, ax = plt.subplots(figsize=(9, 4))
    idx = tr.step_index
    for k in np.unique(idx):  # one line per step: no jump across the relabeling
        ax.plot(tr.swing[idx == k, 0], tr.swing[idx == k, 1], lw=0.8, color="tab:blue")
    ax.set(xlabel="l_f: swing foot ahead of stance foot (m)",
           ylabel="h_f: swing foot height (m)", title="swing-foot trajectory, every step")
    paths.append(_save(fig, out / "foot_trajectory.png"))
    return paths


def plot_contact(log: RunLog, path: Path, delta_N_ratio: float = 0.1,
                 k_f: float = 0.8) -> Path:
    """N and |F/N| against their limits (paper Fig. 4); m is the true mass."""
    tr = log
    mg = log.mass * GRAVITY
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax[0].plot(tr.t, tr.contact[:, 1], label="N")
    ax[0].axhline(delta_N_ratio * mg, color="r", ls="--", label=f"{delta_N_ratio} m g")
    ax[0].set(ylabel="normal force N (N)", title="(a) vertical contact force")
    ax[0].legend(fontsize=8)
    ax[1].plot(tr.t, np.abs(tr.contact[:, 0] / tr.contact[:, 1]), label="|F/N|")
    ax[1].axhline(k_f, color="r", ls="--", label=f"k_f = {k_f}")
    ax[1].set(xlabel="time (s)", ylabel="|F/N|", title="(b) friction constraint")
    ax[1].legend(fontsize=8)
    return _save(fig, path)


def plot_stones(log: RunLog, path: Path) -> Path:
    """Swing-foot horizontal position vs the moving window, per step (paper Fig. 3)."""
    tr = log
    idx = tr.step_index
    n = max(1, int(idx.max()) + 1 if len(idx) else 1)
    cols = min(5, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 2.6 * rows), squeeze=False)
    for k in range(n):
        ax = axes[k // cols][k % cols]
        sel = idx == k
        ax.plot(tr.tau[sel], tr.swing[sel, 0], color="tab:blue", lw=2, label="l_f")
        ax.plot(tr.tau[sel], log.windows[sel, 0], color="tab:orange", lw=0.8)
        ax.plot(tr.tau[sel], log.windows[sel, 1], color="tab:red", lw=0.8)
        ax.set_title(f"step {k + 1}", fontsize=9)
        ax.set_xlabel("tau (s)", fontsize=8)
        if k % cols == 0:
            ax.set_ylabel("l_f (m)", fontsize=8)
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].axis("off")
    fig.suptitle("swing-foot horizontal position (blue) and stone window (orange/red)")
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
