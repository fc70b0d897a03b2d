"""Design of the shipped gait family by continuation along a step-length grid.

Each grid point ``L`` is one periodic HZD gait optimized with :func:`optimize_gait`
under the design's requirements (:class:`GaitSpec`: torque, contact and friction
margins, clearance, Poincare bound), its step length held in ``L +- band`` and its step
duration in ``step_duration``. The grid is walked outward from the shipped gaits
(continuation, Allgower and Georg): the point nearest a shipped gait starts from that
gait's decision vector, every other point from its designed neighbour's. A neighbour's
optimum is a near-feasible start, so SLSQP stays on one branch of optima and the
Bezier coefficients vary smoothly along the grid, which is what makes interpolation
between members (:class:`stepstone_gym.family.GaitFamily`) meaningful.

Each member is verified in closed loop (:func:`verify_gait`: fixed point, Poincare
eigenvalues, torque and contact figures) before it is kept. A point whose optimum
misses a requirement ends the continuation in its direction: the family's range is
what was designed, and the report says where it stopped.

:func:`check_family` checks the interpolation between members on a grid finer than
the shipped one (``per_interval`` gaits between each pair of neighbours): each
interpolated gait's hybrid-zero-dynamics orbit (exact on the design's grid: torques,
contact forces, Poincare factor) and its closed-loop verification, against the paper's
limits (|u| <= 150 N m, N >= 0.1 m g, |F/N| <= 0.8, a stable closed-loop orbit) and,
reported beside them, the design's tighter margins.

The run is resumable: each member is written to ``work_dir`` as it is designed and a
later run skips the members already there.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from agents.gait_design.optimize import GaitSpec, evaluate_orbit, optimize_gait
from agents.gait_design.verify import verify_gait
from stepstone_gym.family import GaitFamily
from stepstone_gym.gait import Gait
from stepstone_gym.model import GRAVITY, RabbitModel


def _default_grid() -> tuple[float, ...]:
    return tuple(round(0.25 + 0.025 * i, 3) for i in range(15))  # 0.25 .. 0.60 m


@dataclass(frozen=True)
class FamilySpec:
    """Requirements of the family (SI units).

    Attributes:
        step_lengths: the grid of step lengths, m, ascending.
        band: each member's step length lies in ``L +- band``, m.
        step_duration: every member's step duration lies in this range, s (the speed
            range of member ``L`` is ``L / step_duration``).
        design: the margins every member is designed to (its step length and speed
            ranges are replaced per member).
    """

    step_lengths: tuple[float, ...] = field(default_factory=_default_grid)
    band: float = 0.004
    step_duration: tuple[float, float] = (0.44, 0.50)
    design: GaitSpec = field(default_factory=GaitSpec)

    def __post_init__(self) -> None:
        L = np.asarray(self.step_lengths, dtype=float)
        if L.ndim != 1 or L.size < 2 or np.any(np.diff(L) <= 0) or L[0] <= 0:
            raise ValueError("step_lengths must be >= 2 positive values, ascending")
        if not 0.0 < self.band < 0.5 * float(np.min(np.diff(L))):
            raise ValueError("band must be positive and under half the grid spacing")
        lo, hi = self.step_duration
        if not 0.0 < lo < hi:
            raise ValueError("step_duration must satisfy 0 < low < high")

    def member_spec(self, L: float) -> GaitSpec:
        """The design requirements of the member at step length ``L``."""
        lo, hi = self.step_duration
        return replace(self.design, step_length=(L - self.band, L + self.band),
                       speed=(L / hi, L / lo))


def continuation_order(grid: Sequence[float], seeds: Sequence[float]) -> list[tuple[int, int]]:
    """The order in which the grid is designed.

    Args:
        grid: step lengths, ascending, m.
        seeds: the seed gaits' step lengths, m.

    Returns:
        ``(point, start)`` pairs: ``start >= 0`` is the grid point whose design starts
        this one; ``start = -1 - k`` means seed ``k``.
    """
    grid = np.asarray(grid, dtype=float)
    order: list[tuple[int, int]] = []
    done: set[int] = set()
    for k, L in enumerate(seeds):
        i = int(np.argmin(np.abs(grid - L)))
        if i not in done:
            order.append((i, -1 - k))
            done.add(i)
    # Outward from the designed points, nearest the seeds first.
    while len(done) < grid.size:
        for i in sorted(done):
            for j in (i - 1, i + 1):
                if 0 <= j < grid.size and j not in done:
                    order.append((j, i))
                    done.add(j)
    return order


def design_family(
    spec: FamilySpec, seeds: Sequence[Gait], work_dir: str | Path,
    log: Callable[[str], None] = print,
) -> GaitFamily:
    """Design (or resume) the family and return the verified members.

    Args:
        spec: the family's requirements.
        seeds: designed gaits whose decision vectors start the continuation.
        work_dir: one JSON per member is written here; present members are reused.
        log: receives one line per member.
    """
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    seed_L = [float(g.info["verification"]["step_length_m"]) for g in seeds]
    designed: dict[int, Gait] = {}
    failed: set[int] = set()
    for i, start in continuation_order(spec.step_lengths, seed_L):
        L = spec.step_lengths[i]
        path = work / f"member_{L:.3f}.json"
        if path.exists():
            designed[i] = Gait.from_dict(json.loads(path.read_text()))
            log(f"L={L:.3f} m: reused {path}")
            continue
        origin = seeds[-1 - start] if start < 0 else designed.get(start)
        if origin is None or start in failed:
            failed.add(i)
            log(f"L={L:.3f} m: skipped (its neighbour was not designed)")
            continue
        t0 = time.perf_counter()
        gait, _, ok = optimize_gait(spec.member_spec(L),
                                    x0=np.asarray(origin.info["decision_vector"]))
        report = verify_gait(gait) if ok else None
        if report is None or report["poincare_eig_max"] >= 1.0:
            failed.add(i)
            log(f"L={L:.3f} m: not designed ({gait.info['optimizer']['message']}; "
                f"constraints met: {ok}) in {time.perf_counter() - t0:.0f} s")
            continue
        gait = Gait(alpha=gait.alpha, theta_plus=gait.theta_plus,
                    theta_minus=gait.theta_minus, info=dict(gait.info, verification=report))
        gait.save(path)
        designed[i] = gait
        log(f"L={L:.3f} m: step {report['step_length_m']:.4f} m in "
            f"{report['step_duration_s']:.3f} s, |eig| {report['poincare_eig_max']:.3f}, "
            f"peak |u| {report['peak_torque_Nm']:.1f} N m, in {time.perf_counter() - t0:.0f} s")
    members = [designed[i] for i in sorted(designed)]
    return GaitFamily(members, info={"design": _spec_dict(spec), "not_designed":
                                     [spec.step_lengths[i] for i in sorted(failed)]})


def _spec_dict(spec: FamilySpec) -> dict:
    return asdict(spec)


#: The paper's limits an interpolated member must keep (torque N m, N / (m g), |F/N|).
PAPER_LIMITS = (150.0, 0.1, 0.8)


def check_family(family: GaitFamily, design: GaitSpec | None = None, per_interval: int = 1,
                 log: Callable[[str], None] = print) -> list[dict]:
    """Check the interpolated gaits between the members (module docstring).

    Args:
        family: the family.
        design: the design margins reported beside the paper's limits (default
            :class:`GaitSpec`'s).
        per_interval: interpolated gaits between each pair of neighbours, evenly spaced.
        log: receives one line per gait.

    Returns:
        One row per interpolated gait: its step length parameter, the orbit's and the
        closed loop's figures, ``within_limits`` (the paper's) and ``within_design``.
    """
    design = design or GaitSpec()
    model = RabbitModel()
    mg = model.mass * GRAVITY
    u_max, n_min, f_max = PAPER_LIMITS
    rows = []
    L = family.step_lengths
    for k in range(len(L) - 1):
        for w in np.arange(1, per_interval + 1) / (per_interval + 1):
            p = float((1 - w) * L[k] + w * L[k + 1])
            gait = family.member(p)
            ev = evaluate_orbit(gait, model, design.grid)
            gait = Gait(alpha=gait.alpha, theta_plus=gait.theta_plus,
                        theta_minus=gait.theta_minus,
                        info=dict(gait.info, zeta_minus=float(ev.zeta[-1])))
            try:
                v = verify_gait(gait)
            except RuntimeError:
                v = None
            row = {
                "parameter_m": p, "orbit_step_m": ev.step_length,
                "orbit_duration_s": ev.step_duration, "hzd_poincare": ev.poincare,
                "peak_torque_Nm": float(np.abs(ev.u).max()),
                "min_N_over_mg": float(ev.N.min() / mg),
                "max_F_over_N": float(np.max(np.abs(ev.F) / ev.N)),
                "closed_loop_eig_max": None if v is None else v["poincare_eig_max"],
                "closed_loop_step_m": None if v is None else v["step_length_m"],
            }
            row["within_limits"] = bool(
                v is not None and v["poincare_eig_max"] < 1.0 and ev.zeta.min() > 0.0
                and row["peak_torque_Nm"] <= u_max and row["min_N_over_mg"] >= n_min
                and row["max_F_over_N"] <= f_max)
            row["within_design"] = bool(
                row["within_limits"] and row["peak_torque_Nm"] <= design.max_torque
                and row["min_N_over_mg"] >= design.min_N_over_mg
                and row["max_F_over_N"] <= design.max_F_over_N + 1e-3
                and ev.poincare < design.max_poincare)
            rows.append(row)
            log(f"L={p:.4f} m: orbit step {ev.step_length:.4f} m in {ev.step_duration:.3f} s, "
                f"peak |u| {row['peak_torque_Nm']:.1f} N m, |F/N| {row['max_F_over_N']:.3f}, "
                f"closed-loop |eig| {row['closed_loop_eig_max'] or float('nan'):.3f}, "
                f"limits {'ok' if row['within_limits'] else 'NOT met'}")
    return rows
