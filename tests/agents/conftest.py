"""Fixtures of the agents tests: a residual policy trained (briefly) on the gait library."""

import pytest


@pytest.fixture(scope="session")
def library_policy(tmp_path_factory):
    """The path of a PPO residual on the gait library, 64 policy steps on two stones.

    Untrained in any useful sense: it exercises loading, composition and evaluation of
    a residual whose saved configuration names the library base.
    """
    from agents.training.sb3 import train

    out = tmp_path_factory.mktemp("library_policy")
    train(out, base="library", steps=64, n_envs=1, n_steps=64, n_stones=2, max_seconds=2.0,
          checkpoint_every=64, eval_every=0)
    return out / "ppo_residual.zip"
