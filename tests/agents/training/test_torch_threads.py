"""The training path sets torch's threads by itself; OMP_NUM_THREADS keeps the user's."""

import pytest
import torch

from agents.training.config import TrainConfig
from agents.training.run import TORCH_THREADS, limit_torch_threads
from agents.training.sb3 import make_training_env


@pytest.fixture
def threads():
    """torch, its thread count restored after the test."""
    before = torch.get_num_threads()
    yield torch
    torch.set_num_threads(before)


def test_the_training_env_sets_one_thread(threads, monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    threads.set_num_threads(2)
    make_training_env(TrainConfig(mode="direct", filter_on=False)).close()
    assert threads.get_num_threads() == TORCH_THREADS == 1


def test_omp_num_threads_is_the_users_choice(threads, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    threads.set_num_threads(2)
    assert limit_torch_threads() == 2
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert limit_torch_threads(3) == 3
    with pytest.raises(ValueError, match="threads must be >= 1"):
        limit_torch_threads(0)
