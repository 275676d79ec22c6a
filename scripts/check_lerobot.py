"""Loads an `astra export lerobot` folder with LeRobot itself and checks it against its source.

    python scripts/check_lerobot.py DATASET EXPORT

DATASET is the `astra generate` folder, EXPORT the `astra export lerobot DATASET EXPORT`
folder. Needs `lerobot` (0.4.x on Python 3.11; `pip install lerobot`), run offline. Checks:
LeRobotDataset's frame and episode counts; for every episode, each frame's action (the label
of labelled data, else the executed keypose, as bin centres), its proprioception, its task
string (the prompt) and its indices; the metadata's tasks index (pandas) and statistics.
Exit 0 when everything matches; prints what it checked.
"""

import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")


def bin_values(space, bins):
    """The bin centres of ActionSpace::values (x, y, z, roll, pitch, yaw; gripper as its bin)."""
    lo, hi = space["lo"], space["hi"]
    pos, rot = space["position_bins"], space["rotation_bins"]
    out = []
    for d in range(6):
        if d < 3:
            a, b, n = lo[d], hi[d], pos[d]
        else:
            a, b, n = -math.pi, math.pi, rot
        out.append(a + (bins[d] + 0.5) * (b - a) / n)
    out.append(float(bins[6]))
    return out


def main():
    src, root = Path(sys.argv[1]), Path(sys.argv[2])
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    import pandas as pd

    header = json.loads((src / "dataset.json").read_text())
    labelled = header.get("labels") == "expert"
    episodes = [json.loads(p.read_text()) for p in sorted((src / "episodes").glob("*.json"))]
    episodes = [e for e in episodes if e["steps"]]
    frames = sum(len(e["steps"]) for e in episodes)

    ds = LeRobotDataset("astra/export", root=root)
    assert len(ds) == frames, (len(ds), frames)
    assert ds.meta.total_episodes == len(episodes), (ds.meta.total_episodes, len(episodes))
    tasks = pd.read_parquet(root / "meta/tasks.parquet")
    assert tasks.index.name == "task", tasks.index.name
    assert list(tasks["task_index"]) == list(range(len(tasks))), tasks
    worst = 0.0
    i = 0
    for e_index, e in enumerate(episodes):
        for t, step in enumerate(e["steps"]):
            item = ds[i]
            assert int(item["index"]) == i and int(item["frame_index"]) == t, (i, t)
            assert int(item["episode_index"]) == e_index, (i, e_index)
            assert item["task"] == e["prompt"], (item["task"], e["prompt"])
            want = bin_values(header["action_space"], step["label"] if labelled else step["action"])
            got = item["action"].tolist()
            worst = max(worst, max(abs(a - b) for a, b in zip(got, want)))
            state = item["observation.state"].tolist()
            for a, b in zip(state, step["proprio"]):
                assert abs(a - b) <= 1e-6 * max(1.0, abs(b)), (i, a, b)
            i += 1
    assert worst < 1e-5, worst
    stats = ds.meta.stats
    assert stats is not None and "action" in stats, "no statistics"
    for key in ["mean", "std", "min", "max", "q01", "q99"]:
        assert len(stats["action"][key]) == 7, key
    print(
        f"ok: LeRobotDataset loaded {len(ds)} frames of {ds.meta.total_episodes} episodes "
        f"(fps {ds.fps}, {len(tasks)} tasks); every frame's action (max error {worst:.2e}), "
        f"proprioception, task string and indices match the source"
    )


if __name__ == "__main__":
    main()
