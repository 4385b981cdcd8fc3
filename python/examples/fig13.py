"""Fig. 13 of the paper from Python: actions per episode of interactive RL for L = 0.1 ... 0.9
and of RL with affordances, 100 runs x 100 episodes, through the sweep server (irlab.sweep),
plotted with pandas and matplotlib.

    python3 python/examples/fig13.py [--runs 100] [--out fig13.png]
"""

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import irlab

parser = argparse.ArgumentParser()
parser.add_argument("--runs", type=int, default=100)
parser.add_argument("--out", default="fig13.png")
args = parser.parse_args()

# The sweep, as a dict of the shape of a sweep file: the grid over L, then aff as an extra point.
plan = {
    "name": "fig13",
    "runs": args.runs,
    "episodes": 100,
    "seed": 1,
    "params": {"method": "irl"},
    "grid": {"feedback": [0.1, 0.3, 0.5, 0.7, 0.9]},
    "points": [{"method": "aff"}],
}
result = irlab.sweep(plan)

# One row per point and episode; join each point's parameters to its rows.
frame = result.episodes.merge(result.points[["point", "method", "feedback"]], on="point")
fig, ax = plt.subplots(figsize=(7, 4.5))
for (method, feedback), curve in frame.groupby(["method", "feedback"], dropna=False, sort=False):
    label = "RL with affordances" if method == "aff" else f"IRL, L = {feedback:g}"
    line, = ax.plot(curve["episode"], curve["mean_steps"], label=label, lw=1.2)
    ax.fill_between(curve["episode"], curve["mean_steps"] - curve["ci95_steps"],
                    curve["mean_steps"] + curve["ci95_steps"], color=line.get_color(), alpha=0.15, lw=0)
ax.set_xlabel("episode")
ax.set_ylabel("actions per episode (mean, 95 % CI)")
ax.set_yscale("log")
ax.set_title(f"Fig. 13: interactive RL over L ({args.runs} runs)")
ax.legend()
fig.tight_layout()
fig.savefig(args.out, dpi=120)
first = frame[frame["episode"] == 1].set_index("point")["mean_steps"]
print(f"actions in episode 1 per point: {first.round(1).to_dict()}; figure in {args.out}")
