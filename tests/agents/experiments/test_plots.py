"""The figures, on a synthetic two-step log: files written, whole swing path on the axes,
failures marked, force spikes clipped and annotated."""

import matplotlib.pyplot as plt
import numpy as np

from agents.experiments.plots import (
    CLIPPED_GID,
    FAILURE_GID,
    FRICTION,
    contact_figure,
    failure_events,
    plot_contact,
    plot_stones,
    plot_torques,
    plot_walk,
    stones_figure,
    torques_figure,
)
from agents.experiments.runner import RunLog, Touchdown

TICKS = 60  # per step
SPIKE_N = 5000.0  # a touchdown spike, N: far above the weight-bearing force


def synthetic_log(failed: bool) -> RunLog:
    """Two steps; the swing foot goes from 0.3 m behind to 0.4 m ahead; the second step
    lands outside its window and, when ``failed``, ends the run with a fall."""
    n = 2 * TICKS
    s = np.tile(np.linspace(0.0, 1.0, TICKS), 2)
    swing = np.column_stack([-0.3 + 0.7 * s, 0.1 * np.sin(np.pi * s)])
    N = np.full(n, 400.0)
    N[TICKS] = SPIKE_N
    F = 0.3 * N
    F[TICKS + 1] = 0.9 * N[TICKS + 1]  # one tick over the friction limit
    u = np.zeros((n, 4))
    u[10, 0] = 150.0
    friction = np.zeros(n, bool)
    friction[TICKS + 1] = True
    footstep = np.zeros(n, bool)
    footstep[-1] = True
    return RunLog(
        t=np.arange(n) * 1e-3, q=np.zeros((n, 7)), qd=np.zeros((n, 7)), u=u,
        contact=np.column_stack([F, N]), swing=swing, tau=s * 0.35,
        stance=np.repeat([0, 1], TICKS), windows=np.tile([0.35, 0.45], (n, 1)),
        step_index=np.repeat([0, 1], TICKS),
        touchdowns=[Touchdown(0, 0.06, 0.06, 0.4, 0.05), Touchdown(1, 0.12, 0.06, 0.4, -0.01)],
        termination="fall" if failed else None, success=not failed, mass=47.0,
        relaxed=np.zeros(n, bool),
        violations={"normal_force": np.zeros(n, bool), "friction": friction,
                    "footstep": footstep},
    )


def failure_artists(fig) -> list:
    return [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == FAILURE_GID]


def test_failure_events_merge_a_tick_and_name_the_end():
    events = failure_events(synthetic_log(failed=True))
    assert [e.tick for e in events] == [TICKS + 1, 2 * TICKS - 1]
    assert events[0].text == "friction violated"
    assert events[1].text == "footstep violated\nended: fall"


def test_stones_figure_shows_the_whole_swing_path_and_marks_the_failure():
    log = synthetic_log(failed=True)
    fig = stones_figure(log, "synthetic")
    tops = [ax for ax in fig.axes if ax.get_title().startswith("step")]
    assert len(tops) == 2
    for ax in tops:
        lo, hi = ax.get_ylim()
        assert lo <= log.swing[:, 0].min() and hi >= log.swing[:, 0].max()
    assert "-10.0 mm" in tops[1].get_title()
    texts = [a.get_text() for a in failure_artists(fig) if hasattr(a, "get_text")]
    assert "footstep violated\nended: fall" in texts
    assert fig.legends and not any(ax.get_legend() for ax in fig.axes)  # one, outside
    plt.close(fig)


def test_a_successful_run_has_no_failure_marker():
    log = synthetic_log(failed=False)
    log.violations = {}
    for fig in (stones_figure(log), contact_figure(log), torques_figure(log)):
        assert not failure_artists(fig)
        plt.close(fig)


def test_contact_figure_cuts_the_spike_at_the_margins_and_writes_its_value():
    fig = contact_figure(synthetic_log(failed=True), "synthetic")
    normal, ratio = fig.axes[0], fig.axes[1]
    assert normal.get_ylim()[1] < SPIKE_N
    assert FRICTION < ratio.get_ylim()[1] < 2 * FRICTION
    clipped = [a.get_text() for a in normal.texts if a.get_gid() == CLIPPED_GID]
    assert clipped == [f"{SPIKE_N:.0f} N"]
    assert failure_artists(fig)
    plt.close(fig)


def test_the_figure_functions_write_their_files(tmp_path):
    log = synthetic_log(failed=True)
    written = [plot_stones(log, tmp_path / "fig3.png"), plot_contact(log, tmp_path / "fig4.png"),
               plot_torques(log, tmp_path / "torques.png"), *plot_walk(log, tmp_path / "walk")]
    assert len(written) == 7
    assert all(p.stat().st_size > 10_000 for p in written)
