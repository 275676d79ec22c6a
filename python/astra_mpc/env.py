"""The Gymnasium environment over the Rust core (``astra_mpc._core.Core``)."""

from __future__ import annotations

import json
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._core import Core

#: The splits of the built-in evaluation suite (``scenarios/suites/eval.toml``).
EVAL_SPLITS = tuple(Core("eval").splits())


#: The bound of the observation's lengths (m) and angles (rad): the robot reaches about a
#: metre, objects fall no further than the floor.
BOUND = 10.0


class AstraPickPlace(gym.Env):
    """Pick the object the prompt names and place it into the container it names.

    One ``step`` is one keypose: the TCP pose to reach and the gripper command to carry out
    there. The Rust core plans the motion in the scene as it is, executes it in the simulator
    through the Controller, and runs the gripper; the next observation is the world after it.

    Args:
        suite: a suite file, or a built-in suite's name (``eval``, ``train``, ``disturbed``,
            ``shape-scale``, ``train-tall``).
        split: draw only this split's tasks (as ``astra run --split``).
        task: always this task (as ``astra run --task``).
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns the camera image).
        action_space: ``"discrete"`` (``MultiDiscrete``: one bin per dimension over the
            workspace box, each at its bin's centre) or ``"continuous"`` (``Box``: x, y, z in m
            in the robot's base frame, bounded by the arm's reach, roll, pitch, yaw in rad,
            ``R = Rz(yaw)·Ry(pitch)·Rx(roll)``, gripper below 0.5 closes, else opens).
        width, height: the camera image's size (px).

    Observation (a dict):
        ``proprio`` (17,) float32: joint positions, finger, gripper width, grasp status, TCP
        pose (``Core.proprio_features()``); ``objects`` (max_objects, 14) float32: one token per
        object (``Core.object_features()``), in an order drawn per episode from its seed (the
        target is not first: the prompt says which it is), zero-padded; ``object_mask``
        (max_objects,): 1 for an object in the scene; ``prompt_tokens`` (max_prompt,) int64:
        the prompt's word ids (``vocabulary``), padded with 0; ``prompt``: the prompt's text.

    Reward 1 on success (the target at rest in the container, the hand off it), else 0.
    ``terminated`` on success; ``truncated`` when the suite's decision budget or time limit is
    spent. ``info``: task, split, seed, target, container, objects (the words of each slot of
    ``objects``), target_index and container_index (their slots), decisions,
    grasp_attempts, grasped, held, success, sim_time_s, outcome (of the last decision:
    reached, planning_failed, preempted, timed_out, stopped, interrupted), outcome_detail,
    planning_failure, failure (why it ended without success). ``core.last_step_wall_s``: the
    last step's wall time inside Rust.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        suite: str = "eval",
        split: str | None = None,
        task: str | None = None,
        render_mode: str | None = None,
        action_space: str = "discrete",
        width: int = 320,
        height: int = 240,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r}: the environment renders "
                f"{self.metadata['render_modes']} (or None)"
            )
        if action_space not in ("discrete", "continuous"):
            raise ValueError(
                f"action_space {action_space!r}: choose 'discrete' or 'continuous'"
            )
        self.core = Core(suite, split, task, width, height)
        self.render_mode = render_mode
        self.action_kind = action_space
        self.vocabulary = self.core.vocabulary()
        n = self.core.max_objects
        charset = sorted(
            {c for w in self.vocabulary if not w.startswith("<") for c in w} | {" "}
        )
        # Lengths (m) and angles (rad) within +-BOUND, the word ids within the vocabulary.
        features = Core.object_features()
        ids = [f.endswith("_id") for f in features]
        v = len(self.vocabulary) - 1
        lo = np.array([0.0 if i else -BOUND for i in ids], dtype=np.float32)
        hi = np.array([v if i else BOUND for i in ids], dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "proprio": spaces.Box(
                    -BOUND, BOUND, (len(Core.proprio_features()),), np.float32
                ),
                "objects": spaces.Box(
                    np.tile(lo, (n, 1)), np.tile(hi, (n, 1)), (n, len(features)), np.float32
                ),
                "object_mask": spaces.MultiBinary(n),
                "prompt_tokens": spaces.Box(
                    0, len(self.vocabulary) - 1, (self.core.max_prompt,), np.int64
                ),
                "prompt": spaces.Text(
                    max_length=max(self.core.max_prompt_chars, 1),
                    min_length=1,
                    charset="".join(charset),
                ),
            }
        )
        if action_space == "discrete":
            self.action_space = spaces.MultiDiscrete(
                np.array(self.core.action_bins(), dtype=np.int64)
            )
        else:
            low, high = self.core.action_bounds()
            self.action_space = spaces.Box(
                np.array(low), np.array(high), (len(low),), np.float64
            )

    def _observation(self, raw: dict[str, Any]) -> dict[str, Any]:
        n = self.core.max_objects
        return {
            "proprio": np.asarray(raw["proprio"], dtype=np.float32),
            "objects": np.asarray(raw["objects"], dtype=np.float32).reshape(n, -1),
            "object_mask": np.asarray(raw["object_mask"], dtype=np.int8),
            "prompt_tokens": np.asarray(raw["prompt_tokens"], dtype=np.int64),
            "prompt": raw["prompt"],
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """The episode of ``seed`` (the one ``astra run SUITE --split S --seed N`` runs); without
        one, a seed drawn from the environment's generator."""
        if seed is not None and not 0 <= int(seed) < 2**64:
            raise ValueError(f"seed {seed}: must be in [0, 2**64)")
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**63 - 1))
        obs, info = self.core.reset(int(seed))
        return self._observation(obs), info

    def _checked(self, action: Any) -> np.ndarray:
        a = np.asarray(action)
        want = self.action_space.shape
        if a.shape != want:
            raise ValueError(f"action of shape {a.shape}: the action space wants {want}")
        if self.action_kind == "discrete":
            if a.dtype.kind not in "iu":
                if a.dtype.kind != "f" or not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
                    raise ValueError(
                        f"action {a.tolist()}: bins must be integers (dtype {a.dtype})"
                    )
            names = Core.action_names()
            for d, (b, n) in enumerate(zip(a.tolist(), self.action_space.nvec.tolist())):
                if not 0 <= b < n:
                    raise ValueError(f"action {names[d]} = {b}: bins run from 0 to {n - 1}")
        elif a.dtype.kind not in "iuf":
            raise ValueError(f"action {a.tolist()}: must be numbers (dtype {a.dtype})")
        return a

    def step(
        self, action: Any
    ) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        a = self._checked(action)
        if self.action_kind == "discrete":
            raw = self.core.step_bins([int(v) for v in a])
        else:
            raw = self.core.step_continuous([float(v) for v in a])
        obs, reward, terminated, truncated, info = raw
        return self._observation(obs), reward, terminated, truncated, info

    def expert_action(self) -> np.ndarray:
        """The scripted expert's action for the current decision, in this environment's action
        space: while every executed action was the expert's own, what ``astra run`` does next;
        after another actor's action, the expert's label of the observation (DAgger's)."""
        if self.action_kind == "discrete":
            return np.asarray(self.core.expert_bins(), dtype=np.int64)
        return np.asarray(self.core.expert_continuous(), dtype=np.float64)

    def record(self) -> dict[str, Any]:
        """The episode's record so far, as ``astra run --json`` prints it (every decision's
        observation, keypose and outcome; the failure cause)."""
        return json.loads(self.core.record())

    def render(self) -> np.ndarray | None:
        """The camera image (height, width, 3) uint8 with ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() without a render_mode: make the environment with "
                'render_mode="rgb_array"'
            )
            return None
        rgb, h, w = self.core.render()
        return np.frombuffer(rgb, dtype=np.uint8).reshape(h, w, 3)


def register_envs() -> None:
    """Registers ``astra_mpc/PickPlace-v0`` (the evaluation suite, every split),
    ``astra_mpc/PickPlace-<split>-v0`` for each evaluation split and
    ``astra_mpc/PickPlaceTrain-v0`` (the training suite)."""
    entry = "astra_mpc.env:AstraPickPlace"
    ids = [("astra_mpc/PickPlace-v0", {"suite": "eval"})]
    ids += [
        (f"astra_mpc/PickPlace-{s}-v0", {"suite": "eval", "split": s}) for s in EVAL_SPLITS
    ]
    ids.append(("astra_mpc/PickPlaceTrain-v0", {"suite": "train"}))
    for env_id, kwargs in ids:
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, kwargs=kwargs)
