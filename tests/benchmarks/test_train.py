"""``train_ticks_per_s`` (make bench): the measurement's counts, not its speed."""

from benchmarks.train import measure_train_speed


def test_measure_train_speed_counts_the_timed_rollouts():
    r = measure_train_speed(rollouts=2, n_steps=32)
    # Two rollouts of 32 policy steps of 10 ticks: the first is left out of the timing.
    # An episode that ends inside a policy step shortens it (at most 9 ticks each).
    assert 300 <= r["train_ticks"] <= 320 and r["train_wall_s"] > 0
    assert r["train_ticks_per_s"] == r["train_ticks"] / r["train_wall_s"]
    assert (r["train_base"], r["train_envs"], r["train_filter_on"]) == ("hzd", 1, True)
