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
    assert astra_mpc.EVAL_SPLITS[0] == "seen_0" and len(astra_mpc.EVAL_SPLITS) == 8


def test_observation_layout():
    env = make()
    features = Core.object_features()
    vocab = {w: i for i, w in enumerate(env.vocabulary)}
    target_slots = set()
    for seed in range(8):
        obs, info = env.reset(seed=seed)
        assert obs in env.observation_space
        n = int(obs["object_mask"].sum())
        # target, container and 2-4 distractors, in the first n slots
        assert n == len(info["objects"]) and 4 <= n <= 6
        assert obs["object_mask"][:n].all() and not obs["objects"][n:].any()
        # Each slot's token is the object its words name: size, colour and kind ids.
        for slot, text in enumerate(info["objects"]):
            words = text.split()
            size = words.pop(0) if words[0] in ("small", "large") else None
            token = obs["objects"][slot]
            assert token[features.index("color_id")] == vocab[words[0]], text
            assert token[features.index("kind_id")] == vocab[words[1]], text
            assert token[features.index("size_id")] == (vocab[size] if size else 0), text
            is_container = slot == info["container_index"]
            assert token[features.index("is_container")] == is_container, text
        assert info["objects"][info["target_index"]] in obs["prompt"]
        target_slots.add(info["target_index"])
        # The prompt's tokens are its words' ids, padded with 0.
        words = [env.vocabulary[i] for i in obs["prompt_tokens"] if i != 0]
        assert " ".join(words) == obs["prompt"]
        # proprio: the TCP at the start, over the table in front of the robot.
        names = Core.proprio_features()
        tcp = obs["proprio"][names.index("tcp_x") : names.index("tcp_z") + 1]
        assert 0.2 < tcp[0] < 0.8 and abs(tcp[1]) < 0.5 and 0 < tcp[2] < 0.8
    # The order is drawn per episode: the target is not always in the same slot.
    assert len(target_slots) >= 3, target_slots


def test_reset_without_a_seed_follows_the_seeded_generator():
    env = make()
    env.reset(seed=5)
    _, a = env.reset()
    env.reset(seed=5)
    _, b = env.reset()
    _, c = env.reset()
    assert a == b and a["seed"] != c["seed"] and a["seed"] != 5


def test_the_experts_actions_are_in_the_action_space():
    # Tall stretched objects (train) and knocked, pushed targets (disturbed) included.
    for suite, splits in (("train", ["train"]), ("disturbed", ["disturbed_target", "disturbed_grasp"])):
        for split in splits:
            for kind in ("continuous", "discrete"):
                env = AstraPickPlace(suite=suite, split=split, action_space=kind)
                for seed in range(2):
                    for a in run_expert(env, seed)[0]:
                        assert a in env.action_space, (suite, split, seed, a)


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


def rotation(roll, pitch, yaw):
    """Rz(yaw)·Ry(pitch)·Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def quaternion_matrix(q):
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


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
        for a, step, info in zip(actions, cli["steps"], infos[1:]):
            np.testing.assert_allclose(a[:3], step["action"]["tcp"]["position"], atol=1e-12)
            np.testing.assert_allclose(
                rotation(*a[3:6]), quaternion_matrix(step["action"]["tcp"]["quaternion_xyzw"]),
                atol=1e-9,
            )
            assert (a[6] == 1.0) == (step["action"]["gripper"] == "open")
            outcome = step["outcome"]
            kind = outcome if isinstance(outcome, str) else next(iter(outcome))
            assert info["outcome"] == kind
        np.testing.assert_allclose(
            observations[-1]["proprio"][:7], cli["final_observation"]["q"][:7], atol=1e-5
        )
        assert last["sim_time_s"] == pytest.approx(cli["sim_time_s"], abs=1e-9)
        assert last["grasp_attempts"] == cli["grasp_attempts"]
        # The whole record, every observation of every decision, is the CLI's.
        mine = env.unwrapped.record()
        for r in (mine, cli):
            r.pop("wall_time_s")
        assert mine == cli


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
    with pytest.raises(ValueError, match="x = 18446744073709551615: bins run from 0 to 99"):
        env.step(np.array([2**64 - 1, 50, 10, 0, 0, 0, 1], dtype=np.uint64))
    cont = make(action_space="continuous")
    cont.reset(seed=0)
    with pytest.raises(ValueError, match="z = NaN is not finite"):
        cont.step(np.array([0.5, 0.0, np.nan, 0, 0, 0, 1]))
    with pytest.raises(ValueError, match=r"x = 2 is outside \[-1, 1\]"):
        cont.step(np.array([2.0, 0.0, 0.2, 0, 0, 0, 1]))
    with pytest.raises(ValueError, match="2 values; a keypose has 7"):
        cont.core.step_continuous([0.5, 0.0])
    # None of that was a decision.
    _, _, _, _, info = cont.step(cont.expert_action())
    assert info["decisions"] == 1


def test_bad_arguments_raise_with_a_message(tmp_path):
    with pytest.raises(ValueError, match='no split "seen_9"'):
        AstraPickPlace(split="seen_9")
    with pytest.raises(ValueError, match='suite "evaluation": no such file, and .*no such built-in suite'):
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
