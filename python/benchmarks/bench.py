"""Benchmarks of the Python package (BENCHMARKS.md, "From Python"): irlab.run against the
irlab executable on the same work, and the vectorised environment against a pure-Python
implementation of the same environment and Gymnasium's SyncVectorEnv over the single one.

    python3 python/benchmarks/bench.py [--reps 5] [--irlab target/release/irlab]

Repetitions are interleaved; medians are printed.
"""

import argparse
import statistics
import subprocess
import tempfile
import time
import tomllib
from pathlib import Path

import gymnasium
import numpy as np

import irlab
import irlab.gym

ROOT = Path(__file__).resolve().parents[2]


def run_cli(exe, method, runs, episodes):
    with tempfile.TemporaryDirectory() as d:
        start = time.perf_counter()
        subprocess.run([exe, "run", "--method", method, "--runs", str(runs), "--episodes", str(episodes),
                        "--out", d, "--force"], check=True, capture_output=True)
        total = time.perf_counter() - start
        engine = tomllib.loads((Path(d) / "run.toml").read_text())["execution"]["wall_seconds"]
    return total, engine


def run_python(method, runs, episodes):
    start = time.perf_counter()
    result = irlab.run(method, runs=runs, episodes=episodes)
    return time.perf_counter() - start, result.summary["wall_seconds"]


class PurePythonVector:
    """The same vector environment in plain Python over irlab's tables (lists, a loop over the
    environments), next-step autoreset."""

    def __init__(self, n, affordances, max_steps=10_000):
        next_state, reward, mask = irlab.gym.tables(affordances)
        self.next = next_state.tolist()
        self.reward = reward.tolist()
        self.mask = mask
        self.n, self.max_steps = n, max_steps
        self.state, self.steps, self.ended = [0] * n, [0] * n, [False] * n

    def reset(self):
        self.state, self.steps, self.ended = [0] * self.n, [0] * self.n, [False] * self.n
        return np.array(self.state), {"action_mask": self.mask[self.state]}

    def step(self, actions):
        obs, rew, term, trunc = [0] * self.n, [0.0] * self.n, [False] * self.n, [False] * self.n
        for i, a in enumerate(actions.tolist()):
            if self.ended[i]:
                self.state[i], self.steps[i], self.ended[i] = 0, 0, False
                continue
            s = self.next[self.state[i]][a]
            self.state[i] = s
            self.steps[i] += 1
            rew[i] = self.reward[s]
            term[i] = s == 45 or s == 46
            trunc[i] = self.steps[i] >= self.max_steps
            self.ended[i] = term[i] or trunc[i]
            obs[i] = s
        return np.array(self.state), np.array(rew), np.array(term), np.array(trunc), {
            "action_mask": self.mask[self.state]}


def masked_random(rng, mask):
    # A uniformly random afforded action per environment (numpy, no Python loop).
    return (rng.random(mask.shape) * mask).argmax(axis=1)


def vector_steps_per_second(make, n, steps):
    env = make(n)
    rng = np.random.default_rng(1)
    _, info = env.reset()
    start = time.perf_counter()
    in_step = 0.0
    for _ in range(steps):
        actions = masked_random(rng, info["action_mask"])
        t = time.perf_counter()
        _, _, _, _, info = env.step(actions)
        in_step += time.perf_counter() - t
    return n * steps / (time.perf_counter() - start), n * steps / in_step


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--irlab", default=str(ROOT / "target" / "release" / "irlab"))
    args = parser.parse_args()

    work = [("aff", 4000, 1000), ("irl", 4000, 1000), ("rl", 1000, 1000)]
    for method, runs, episodes in work:
        run_python(method, 2, 2)  # inputs resolved and cached once
        cli_t, py_t, cli_e, py_e = [], [], [], []
        for _ in range(args.reps):
            t, e = run_cli(args.irlab, method, runs, episodes)
            cli_t.append(t), cli_e.append(e)
            t, e = run_python(method, runs, episodes)
            py_t.append(t), py_e.append(e)
        m = statistics.median
        print(f"run {method} {runs}x{episodes}: engine cli {m(cli_e):.3f} s, python {m(py_e):.3f} s "
              f"(ratio {m(py_e) / m(cli_e):.3f}); whole call cli {m(cli_t):.3f} s, python {m(py_t):.3f} s")

    n = 1024
    makes = {
        "irlab.gym.TableCleaningVector": (lambda n: irlab.gym.TableCleaningVector(n, affordances="oracle"), 300),
        "pure Python": (lambda n: PurePythonVector(n, "oracle"), 30),
        "SyncVectorEnv": (lambda n: gymnasium.vector.SyncVectorEnv(
            [lambda: gymnasium.make("irlab/TableCleaning-v0", affordances="oracle")] * n), 10),
    }
    results = {name: [] for name in makes}
    for _ in range(args.reps):
        for name, (make, steps) in makes.items():
            results[name].append(vector_steps_per_second(make, n, steps))
    base = statistics.median(r[0] for r in results["SyncVectorEnv"])
    for name, values in results.items():
        v = statistics.median(r[0] for r in values)
        only = statistics.median(r[1] for r in values)
        print(f"vector {n} envs, random masked actions: {name}: {v / 1e6:.3f} M steps/s with the "
              f"numpy action choice ({v / base:.1f}x SyncVectorEnv), {only / 1e6:.3f} M steps/s in step()")


if __name__ == "__main__":
    main()
