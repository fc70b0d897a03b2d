"""The paper's experiment on the hybrid model (robust vs non-robust CBF-CLF-QP), one gait.

The default gait library at 15 kg is tested in tests/agents/test_gait_library.py.
"""

import json

import pytest

from agents import hzd_agent
from agents.cli import main
from agents.experiments.reproduce import ReproduceSettings, reproduce, summary_cell
from agents.experiments.sweep import sweep, sweep_table


def test_robust_controller_carries_5kg_on_the_paper_stones_without_violations():
    _, rep = reproduce(ReproduceSettings(controller="robust", payload_kg=5.0, gaits="single"))
    assert rep["steps_completed"] == 10 and rep["failure"] is None
    assert rep["landings_inside"] == 10
    assert rep["violations"] == {"normal_force": 0, "friction": 0, "torque": 0, "footstep": 0}
    assert all(s["margin_m"] >= 0 and s["min_N_over_mg"] >= 0.1 and s["max_F_over_N"] <= 0.8
               for s in rep["steps"])


def test_nominal_controller_violates_with_the_same_load():
    _, rep = reproduce(ReproduceSettings(controller="nominal", payload_kg=5.0, gaits="single"))
    assert rep["violating_ticks"] > 0 or rep["failure"] is not None
    assert rep["steps_completed"] < 10


def test_no_load_both_controllers_land_every_stone():
    _, rep = reproduce(ReproduceSettings(controller="nominal", payload_kg=0.0, gaits="single"))
    assert rep["landings_inside"] == 10 and rep["violating_ticks"] == 0


def test_the_family_walk_refuses_calibrated_bounds_and_unknown_gait_sets():
    with pytest.raises(ValueError, match="certified bounds only"):
        ReproduceSettings(gaits="family", bounds="calibrated")
    with pytest.raises(ValueError, match="gaits"):
        ReproduceSettings(gaits="two")


@pytest.mark.parametrize(("flags", "gaits"), [([], "gait library"),
                                              (["--single-gait"], "one gait"),
                                              (["--gaits", "family"], "gait family")])
def test_reproduce_cli_json_keys(tmp_path, flags, gaits):
    out = tmp_path / "r.json"
    code = main(["reproduce", "--payload", "5", "--steps", "3", "--quiet", "--json", str(out),
                 "--figures", str(tmp_path), *flags])
    assert code == 0
    rep = json.loads(out.read_text())
    assert rep["gaits"] == gaits
    assert ("gait_choices" in rep) == (gaits != "one gait")
    for key in ("controller", "payload_kg", "steps_completed", "failure", "landings_inside",
                "violations", "steps"):
        assert key in rep
    assert set(rep["violations"]) == {"footstep", "normal_force", "friction", "torque"}
    for key in ("window_m", "landing_m", "margin_m", "min_N_over_mg", "max_F_over_N",
                "max_torque_Nm", "relaxed_ticks"):
        assert key in rep["steps"][0]
    for figure in ("fig3_stones", "fig4_contact", "torques"):
        assert (tmp_path / f"{figure}_robust_5kg_hybrid.png").exists()


def test_bad_settings():
    with pytest.raises(ValueError):
        ReproduceSettings(controller="magic")
    with pytest.raises(ValueError):
        ReproduceSettings(payload_kg=-1.0)
    assert hzd_agent("nominal").controller.config.robust is False


def _report(completed, inside, violations, failure, controller="robust", payload=0.0):
    return {"controller": controller, "physics": "hybrid", "payload_kg": payload,
            "steps_completed": completed, "landings_inside": inside, "failure": failure,
            "violations": {"normal_force": 0, "friction": 0, "torque": 0, "footstep": 0,
                           **violations},
            "violating_ticks": sum(violations.values())}


def test_summary_cells():
    assert summary_cell(_report(10, 10, {}, None)) == "10 / 10 / 0"
    assert summary_cell(_report(6, 5, {"footstep": 41}, "missed_stone")) == \
        "6 / 5 / 41 (footstep)"
    assert summary_cell(_report(0, 0, {"friction": 1}, "slip")) == "slip in step 1"
    assert summary_cell(_report(5, 5, {"normal_force": 2, "footstep": 3}, "fall")) == \
        "5 / 5 / 5 (2 N, 3 footstep), fall in step 6"


def test_sweep_table_from_real_runs():
    reports = sweep([0.0, 5.0], gaits="single", steps=2)
    assert [(r["controller"], r["payload_kg"]) for r in reports] == [
        ("robust", 0.0), ("robust", 5.0), ("nominal", 0.0), ("nominal", 5.0)]
    table = sweep_table(reports)
    assert table.splitlines()[0] == "| payload | robust, hybrid | nominal, hybrid |"
    assert "| 0 kg | 2 / 2 / 0 | 2 / 2 / 0 |" in table
    assert "largest payload with zero violations, robust on hybrid: 5 kg" in table
    # The nominal QP slips at once with 5 kg (the paper's point).
    assert "largest payload with zero violations, nominal on hybrid: 0 kg" in table


def test_reproduce_on_mujoco_physics():
    """The README's MuJoCo column: the robust library lands 15 kg on the first stones,
    and the violations of the soft contact are counted, not hidden."""
    _, rep = reproduce(ReproduceSettings(controller="robust", payload_kg=15.0, steps=3),
                       physics="mujoco")
    assert rep["physics"] == "mujoco" and rep["steps_completed"] == 3
    assert rep["landings_inside"] == 3
    assert set(rep["violations"]) == {"normal_force", "friction", "torque", "footstep"}


def test_torque_saturation_counts_ticks_at_the_limit_and_where_they_fall():
    import numpy as np

    from agents.experiments.reproduce import torque_saturation
    from agents.experiments.runner import RunLog

    n = 10
    t = np.arange(n) * 1e-3
    step_index = np.array([0] * 5 + [1] * 5)
    u = np.zeros((n, 4))
    u[0, 1] = 150.0    # step 0, 4 ms before its last tick: late with late_s = 5 ms
    u[5, 2] = -150.0   # step 1's first tick: 4 ms before its end as well
    u[7, 0] = 149.0    # below the limit: not counted
    zeros = np.zeros((n, 2))
    log = RunLog(t=t, q=np.zeros((n, 7)), qd=np.zeros((n, 7)), u=u, contact=zeros,
                 swing=zeros, tau=t, stance=np.zeros(n, int), windows=zeros,
                 step_index=step_index)
    assert torque_saturation(log, late_s=5e-3) == {
        "saturated_ticks": 2, "saturated_share": 0.2, "saturated_late_share": 1.0}
    assert torque_saturation(log, late_s=3e-3)["saturated_late_share"] == 0.0


@pytest.mark.slow
def test_the_rows_of_the_soft_contact_carry_5kg_on_mujoco():
    """The robust library on MuJoCo with 5 kg: with the rigid rows the new stance foot
    slid after the second touchdown (a slip in step 3, 14 violating ticks); with the rows
    of the soft contact (its settling after touchdowns, friction at its impedance) every
    stone is landed with no violating tick."""
    _, rep = reproduce(ReproduceSettings(controller="robust", payload_kg=5.0),
                       physics="mujoco")
    assert rep["steps_completed"] == 10 and rep["failure"] is None
    assert rep["landings_inside"] == 10 and rep["violating_ticks"] == 0
