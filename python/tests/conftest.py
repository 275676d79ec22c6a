"""Shared helpers of the Astra-MPC Python tests."""

import os
import pathlib
import shutil

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def astra_bin():
    """The `astra` binary to compare with: ASTRA_BIN (what `cargo test` passes), else
    target/release/astra or astra on PATH."""
    for candidate in (
        os.environ.get("ASTRA_BIN"),
        ROOT / "target" / "release" / "astra",
        shutil.which("astra"),
    ):
        if candidate and pathlib.Path(candidate).is_file():
            return str(candidate)
    pytest.skip("no astra binary: set ASTRA_BIN (cargo test --workspace does)")


def run_expert(env, seed):
    """Steps the expert through the episode of `seed`; (actions, last step's tuple, infos)."""
    obs, info = env.reset(seed=seed)
    actions, infos = [], [info]
    observations = [obs]
    while True:
        a = env.unwrapped.expert_action()
        actions.append(a)
        obs, reward, terminated, truncated, info = env.step(a)
        observations.append(obs)
        infos.append(info)
        if terminated or truncated:
            return actions, observations, infos, reward
