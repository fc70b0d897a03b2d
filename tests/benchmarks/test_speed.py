"""The throughput measurements behind ``make bench`` (keys and consistency, not speed)."""

import pytest

from benchmarks.speed import (
    measure_env_speed,
    measure_filtered_speed,
    measure_vector_env_speed,
    measure_walker2d_speed,
)


def test_speed_measurements():
    ours = measure_env_speed("mujoco", 0.3)
    assert ours["ticks"] > 0 and ours["ticks_per_s"] > 0 and ours["dt"] == 1e-3
    walker = measure_walker2d_speed(0.3)
    assert walker["steps_per_s"] > 0 and walker["dt"] == pytest.approx(0.008)
    assert walker["sim_s_per_wall_s"] == pytest.approx(walker["steps_per_s"] * 0.008)


def test_measure_filtered_speed_keys():
    r = measure_filtered_speed(seconds=0.3)
    assert r["filtered_env_ticks_per_s"] > 0 and r["filtered_ticks"] > 0
    assert 0.0 < r["filter_share_of_tick"] < 1.0
    assert r["filter_us_per_tick"] < r["filtered_step_us_per_tick"]
    # The planning is part of the filter's time, and the first step start plans.
    assert 0.0 < r["filter_planning_us_per_tick"] < r["filter_us_per_tick"]


@pytest.mark.parametrize("mode", ["SameStep", "NextStep"])
def test_measure_vector_env_speed_counts_robot_ticks(mode):
    r = measure_vector_env_speed(3, seconds=0.3, autoreset_mode=mode)
    assert r["num_envs"] == 3 and r["steps"] > 0 and r["episodes"] > 0
    # Next-step autoreset spends a step per ended episode on its reset: not a tick.
    expected = 3 * r["steps"] - (r["episodes"] if mode == "NextStep" else 0)
    assert abs(r["ticks"] - expected) <= 3 and r["ticks_per_s"] > 0


def test_planner_and_cold_start_measurements():
    from benchmarks.bench import bench_cold_start, bench_planner

    r = bench_planner(2)
    assert r["steps"] == 2 and 0.0 < r["median"] <= r["p95"]
    assert bench_cold_start() > 0.0


def test_measure_vector_env_speed_through_the_filter():
    r = measure_vector_env_speed(2, seconds=0.3, filtered=True)
    assert r["ticks"] == 2 * r["steps"] and r["ticks_per_s"] > 0
    # The warm-up's steps (the filters' first plans) are outside the count.
    warm = measure_vector_env_speed(2, seconds=0.3, filtered=True, warmup_steps=3)
    assert warm["ticks"] == 2 * warm["steps"] and warm["ticks_per_s"] > 0
