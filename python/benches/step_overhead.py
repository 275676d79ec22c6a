"""The binding's overhead per step: AstraPickPlace.step's wall time against the same step's
wall time inside Rust (Core.last_step_wall_s: planning, executing, observing).

    target/python-venv/bin/python python/benches/step_overhead.py [--episodes N] [--split S] [--continuous]

(after python/run-tests.sh has built the package into that venv). Prints per-step medians and
means in microseconds; the overhead is Python's argument checks, the call, and turning the
observation's lists into numpy arrays.
"""

import argparse
import statistics
import time

from astra_mpc import AstraPickPlace


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--split", default="seen_2_4")
    ap.add_argument("--continuous", action="store_true")
    args = ap.parse_args()
    env = AstraPickPlace(
        split=args.split, action_space="continuous" if args.continuous else "discrete"
    )
    total, inner, successes = [], [], 0
    for seed in range(args.episodes):
        env.reset(seed=seed)
        done = False
        while not done:
            a = env.expert_action()
            t = time.perf_counter()
            _, reward, terminated, truncated, _ = env.step(a)
            total.append(time.perf_counter() - t)
            inner.append(env.core.last_step_wall_s)
            done = terminated or truncated
        successes += int(reward)
    over = [t - i for t, i in zip(total, inner)]
    us = lambda xs, f: f"{1e6 * f(xs):9.1f}"
    print(f"{args.episodes} episodes ({successes} succeeded), {len(total)} steps, split {args.split}")
    print(f"{'per step (us)':<22}{'median':>9}{'mean':>10}")
    print(f"{'Python step':<22}{us(total, statistics.median)} {us(total, statistics.mean)}")
    print(f"{'inside Rust':<22}{us(inner, statistics.median)} {us(inner, statistics.mean)}")
    print(f"{'binding overhead':<22}{us(over, statistics.median)} {us(over, statistics.mean)}")


if __name__ == "__main__":
    main()
