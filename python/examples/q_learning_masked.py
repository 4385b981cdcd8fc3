"""Your own agent on the task: tabular Q-learning in numpy against the Gymnasium environment,
choosing only afforded actions (info["action_mask"]), with its learning curve beside irlab's
own RL with affordances (SARSA, irlab.run(method="aff")).

    python3 python/examples/q_learning_masked.py [--runs 20] [--episodes 200] [--out curve.png]
"""

import argparse

import gymnasium
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import irlab  # registers irlab/TableCleaning-v0

parser = argparse.ArgumentParser()
parser.add_argument("--runs", type=int, default=20)
parser.add_argument("--episodes", type=int, default=200)
parser.add_argument("--out", default="q_learning_masked.png")
args = parser.parse_args()

ALPHA, GAMMA, EPSILON = 0.3, 0.9, 0.1


def q_learning_run(seed):
    env = gymnasium.make("irlab/TableCleaning-v0", affordances="oracle", max_episode_steps=10_000)
    rng = np.random.default_rng(seed)
    q = rng.random((env.observation_space.n, env.action_space.n))
    q[45:] = 0.0  # terminal states
    steps = []
    for episode in range(args.episodes):
        obs, info = env.reset(seed=seed if episode == 0 else None)
        done, n = False, 0
        while not done:
            mask = info["action_mask"].astype(bool)
            if rng.random() < EPSILON:
                action = rng.choice(np.flatnonzero(mask))
            else:
                action = np.flatnonzero(mask)[np.argmax(q[obs][mask])]
            nxt, reward, terminated, truncated, info = env.step(action)
            if terminated:
                target = reward
            else:
                nmask = info["action_mask"].astype(bool)
                target = reward + GAMMA * (q[nxt][nmask].max() if nmask.any() else 0.0)
            q[obs, action] += ALPHA * (target - q[obs, action])
            obs, n, done = nxt, n + 1, terminated or truncated
        steps.append(n)
    return steps


ours = np.array([q_learning_run(seed) for seed in range(args.runs)])
theirs = irlab.run("aff", runs=args.runs, episodes=args.episodes, affordances="oracle").episodes

episodes = np.arange(1, args.episodes + 1)
fig, ax = plt.subplots(figsize=(7, 4.5))
ax.plot(episodes, ours.mean(axis=0), label="tabular Q-learning in numpy (masked actions)")
ax.plot(theirs["episode"], theirs["mean_steps"], label="irlab aff (SARSA over afforded actions)")
ax.set_xlabel("episode")
ax.set_ylabel(f"actions per episode (mean of {args.runs} runs)")
ax.set_yscale("log")
ax.legend()
fig.tight_layout()
fig.savefig(args.out, dpi=120)
print(f"last 10 episodes: Q-learning {ours[:, -10:].mean():.1f} actions, "
      f"irlab aff {theirs['mean_steps'].iloc[-10:].mean():.1f}; figure in {args.out}")
