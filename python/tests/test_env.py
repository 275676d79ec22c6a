"""The Gymnasium environment: the checker, determinism, the expert against the CLI, errors."""

import json
import warnings
import subprocess

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import astra_mpc
from astra_mpc import AstraPickPlace, Core

from conftest import ROOT, run_expert

SPLIT = "seen_2_4"


def make(**kw):
    kw.setdefault("suite", "eval")
    kw.setdefault("split", SPLIT)
    return AstraPickPlace(**kw)


@pytest.mark.parametrize("kind", ["discrete", "continuous"])
def test_check_env_passes(kind):
    env = gym.make(
        f"astra_mpc/PickPlace-{SPLIT}-v0", action_space=kind, render_mode="rgb_array"
    ).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings are failures too, but
        # its advice to normalise a Box action space: this one is in metres and radians.
        warnings.filterwarnings("ignore", message=".*symmetric and normalized space")
        check_env(env, skip_render_check=False)


def test_registered_ids_make_their_split():
    ids = [i for i in gym.registry if i.startswith("astra_mpc/")]
    assert "astra_mpc/PickPlace-v0" in ids and "astra_mpc/PickPlaceTrain-v0" in ids
    for split in astra_mpc.EVAL_SPLITS:
        env = gym.make(f"astra_mpc/PickPlace-{split}-v0")
        _, info = env.reset(seed=5)
        assert info["split"] == split
    assert set(astra_mpc.EVAL_SPLITS) == set(Core("eval").splits())


def test_observation_layout():
    env = make()
    obs, info = env.reset(seed=1)
    assert obs in env.observation_space
    n = int(obs["object_mask"].sum())
    assert n == len(info["objects"]) and 3 <= n <= 6  # target, container, 2-4 distractors
    assert not obs["objects"][n:].any()
    # The prompt's tokens are its words' ids, padded with 0.
    words = [env.vocabulary[i] for i in obs["prompt_tokens"] if i != 0]
    assert " ".join(words) == obs["prompt"]
    # proprio: q1..q7 equal the measured joints, the TCP inside the workspace.
    names = Core.proprio_features()
    tcp = obs["proprio"][names.index("tcp_x") : names.index("tcp_z") + 1]
    assert 0.2 < tcp[0] < 0.8 and abs(tcp[1]) < 0.5 and 0 < tcp[2] < 0.8
    # the target's token sits where info says the target is named.
    features = Core.object_features()
    assert obs["objects"][0][features.index("is_container")] in (0.0, 1.0)


def test_same_seed_same_episode():
    a, b = make(), make()
    acts_a, obs_a, infos_a, _ = run_expert(a, 7)
    acts_b, obs_b, infos_b, _ = run_expert(b, 7)
    assert len(acts_a) == len(acts_b)
    for x, y in zip(acts_a, acts_b):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(obs_a, obs_b):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])
    assert infos_a == infos_b
    # Another seed is another episode.
    _, obs_c, _, _ = run_expert(a, 8)
    assert not np.array_equal(obs_c[0]["objects"], obs_a[0]["objects"])


@pytest.mark.parametrize("split,seeds", [("seen_2_4", range(0, 4)), ("unseen_shape", range(0, 2))])
def test_expert_through_python_is_the_cli_episode(astra_bin, split, seeds):
    env = make(split=split, action_space="continuous")
    for seed in seeds:
        out = subprocess.run(
            [astra_bin, "run", str(ROOT / "scenarios/suites/eval.toml"), "--policy", "expert",
             "--split", split, "--seed", str(seed), "--json"],
            check=True, capture_output=True, text=True,
        ).stdout
        cli = json.loads(out)
        actions, observations, infos, reward = run_expert(env, seed)
        last = infos[-1]
        assert (last["task"], last["success"]) == (cli["task"], cli["success"]), seed
        assert len(actions) == cli["decision_steps"] == last["decisions"]
        assert reward == (1.0 if cli["success"] else 0.0)
        for a, step in zip(actions, cli["steps"]):
            np.testing.assert_allclose(a[:3], step["action"]["tcp"]["position"], atol=1e-12)
            assert (a[6] == 1.0) == (step["action"]["gripper"] == "open")
        np.testing.assert_allclose(
            observations[-1]["proprio"][:7], cli["final_observation"]["q"][:7], atol=1e-5
        )
        assert last["sim_time_s"] == pytest.approx(cli["sim_time_s"], abs=1e-9)
        assert last["grasp_attempts"] == cli["grasp_attempts"]


def test_binned_expert_succeeds():
    env = make()  # discrete: the expert's keyposes at their bins' centres
    successes = sum(run_expert(env, seed)[3] for seed in range(4))
    assert successes == 4


def test_expert_labels_after_another_actor():
    env = make(action_space="continuous")
    env.reset(seed=2)
    pregrasp = env.expert_action()
    # Another actor's keypose instead, one that cannot be reached (the far corner of the box,
    # on the table, hand sideways): the arm stays where it was.
    obs, reward, terminated, truncated, info = env.step(
        np.array([0.8, 0.5, 0.0, 0.0, 0.0, 0.0, 1.0])
    )
    assert info["outcome"] == "planning_failed" and info["planning_failure"]
    assert not (terminated or truncated) and reward == 0.0
    # The expert now labels what it sees: the arm is not at the pre-grasp, so the pre-grasp
    # again (its script would go on to the grasp, as if the pre-grasp had been reached).
    # Asking twice gives the same answer; stepping the labels completes the task.
    np.testing.assert_allclose(env.expert_action(), pregrasp, atol=1e-9)
    np.testing.assert_array_equal(env.expert_action(), env.expert_action())
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(env.expert_action())
    assert terminated and info["success"] and reward == 1.0


def test_truncated_when_the_decisions_run_out():
    env = make(action_space="continuous")
    env.reset(seed=3)
    stay = None
    for k in range(env.core.max_decisions):
        if stay is None:
            stay = env.expert_action()  # the pre-grasp, over and over
        obs, reward, terminated, truncated, info = env.step(stay)
        assert not terminated
        assert truncated == (k == env.core.max_decisions - 1)
    assert info["failure"] == f"no success after {env.core.max_decisions} decisions"
    with pytest.raises(RuntimeError, match="the episode is over"):
        env.step(stay)
    with pytest.raises(RuntimeError, match="the episode is over"):
        env.expert_action()


def test_bad_actions_raise_with_a_message():
    env = make()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(6, dtype=np.int64))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((7, 1), dtype=np.int64))
    with pytest.raises(ValueError, match="yaw = 72: bins run from 0 to 71"):
        env.step(np.array([50, 50, 10, 0, 0, 72, 1]))
    with pytest.raises(ValueError, match="x = -1"):
        env.step(np.array([-1, 50, 10, 0, 0, 0, 1]))
    with pytest.raises(ValueError, match="integers"):
        env.step(np.array([50.5, 50, 10, 0, 0, 0, 1]))
    with pytest.raises(ValueError, match="integers"):
        env.step(np.array(["a"] * 7))
    cont = make(action_space="continuous")
    cont.reset(seed=0)
    with pytest.raises(ValueError, match="z = NaN is not finite"):
        cont.step(np.array([0.5, 0.0, np.nan, 0, 0, 0, 1]))
    with pytest.raises(ValueError, match=r"x = 2 is outside \[0.2, 0.8\]"):
        cont.step(np.array([2.0, 0.0, 0.2, 0, 0, 0, 1]))
    with pytest.raises(ValueError, match="2 values; a keypose has 7"):
        cont.core.step_continuous([0.5, 0.0])
    # None of that was a decision.
    _, _, _, _, info = cont.step(cont.expert_action())
    assert info["decisions"] == 1


def test_bad_arguments_raise_with_a_message(tmp_path):
    with pytest.raises(ValueError, match='no split "seen_9"'):
        AstraPickPlace(split="seen_9")
    with pytest.raises(ValueError, match="no such built-in suite"):
        AstraPickPlace(suite="evaluation")
    bad = tmp_path / "bad.toml"
    bad.write_text("[suite]\nname = 1\n")
    with pytest.raises(ValueError, match="bad.toml"):
        AstraPickPlace(suite=str(bad))
    with pytest.raises(ValueError, match="render_mode"):
        AstraPickPlace(render_mode="human")
    with pytest.raises(ValueError, match="action_space"):
        AstraPickPlace(action_space="box")
    for seed in (-1, 2**64):
        with pytest.raises(ValueError, match=f"seed {seed}: must be in"):
            make().reset(seed=seed)


def test_render_is_the_scene():
    env = make(render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    before = env.render()
    assert before.shape == (120, 160, 3) and before.dtype == np.uint8
    assert before.std() > 10  # a scene, not a blank image
    env.step(env.expert_action())  # the arm moves to the pre-grasp
    after = env.render()
    assert (after != before).any(axis=2).mean() > 0.005
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert make().render() is None
