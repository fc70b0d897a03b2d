"""``python -m benchmarks.warm``: compile (and cache) every numba kernel once.

numba compiles a kernel the first time it is called and caches the machine code in
``__pycache__`` (``cache=True``); ``make`` runs this once after installing, so that the
first ``gymnasium.make`` + ``step`` of a session does not wait for the compiler. Prints
the time it took (the cold start when the cache was empty).
"""

from __future__ import annotations

import time

import gymnasium
import numpy as np


def _stage(name: str, start: float) -> None:
    print(f"  {name:<40s} done at {time.perf_counter() - start:6.1f} s", flush=True)


def main() -> None:
    """Step the hybrid, MuJoCo and batched envs, the filter, the controller, the certifier."""
    start = time.perf_counter()
    import stepstone_gym
    from agents import HZDAgent
    from safety_filter import SafetyFilterWrapper
    from safety_filter.rabbit.certify import check_bounds

    _stage("imports", start)
    for physics in ("hybrid", "mujoco"):
        env = SafetyFilterWrapper(gymnasium.make(stepstone_gym.ENV_ID, physics=physics))
        obs, _ = env.reset(seed=0)
        agent = HZDAgent()
        for _ in range(3):
            obs, *_ = env.step(agent.predict(obs)[0])
        env.step(np.zeros(4, dtype=np.float32))
        env.close()
        _stage(f"{physics} env, controller and filter", start)
    vec = gymnasium.make_vec(stepstone_gym.ENV_ID, num_envs=2,
                             vectorization_mode="vector_entry_point", physics="hybrid")
    vec.reset(seed=0)
    vec.step(np.zeros((2, 4), dtype=np.float32))
    vec.close()
    _stage("batched env", start)
    check_bounds(samples=8, seed=0)
    _stage("bounds certifier", start)
    print(f"kernels compiled and cached in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
