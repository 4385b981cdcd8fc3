#!/usr/bin/env python3
"""Re-plot Fig. 13 (actions per episode by probability of feedback L) from the data that
`irlab reproduce --out DIR` writes, as an example of using its data without irlab.

    python3 scripts/plot.py DIR [fig13.png] [authors|text]

Needs matplotlib; reads DIR/READING/data/feedback/points.csv and episodes.csv with the csv
module. READING defaults to the reading the report found closer to the paper
(DIR/report.json, "comparison" / "closer").
"""

import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def label(point):
    """The curve's name from its parameters: `L = 0.3`, or `aff (L = 0)` for the reference."""
    if point["method"] == "irl":
        return f"L = {float(point['feedback']):g}"
    return f"{point['method']} (L = 0)"


def main():
    if len(sys.argv) not in (2, 3, 4):
        sys.exit(__doc__)
    out = Path(sys.argv[1])
    target = sys.argv[2] if len(sys.argv) >= 3 else "fig13.png"
    if len(sys.argv) == 4:
        reading = sys.argv[3]
    else:
        with open(out / "report.json") as f:
            reading = json.load(f)["comparison"]["closer"]
    data = out / reading / "data" / "feedback"

    with open(data / "points.csv", newline="") as f:
        points = {row["point"]: row for row in csv.DictReader(f)}
    curves = defaultdict(lambda: ([], [], []))  # episode, mean, 95 % half-width
    runs = 0
    with open(data / "episodes.csv", newline="") as f:
        for row in csv.DictReader(f):
            runs = int(row["runs"])
            episode, mean, half = curves[row["point"]]
            episode.append(int(row["episode"]))
            mean.append(float(row["mean_steps"]))
            half.append(float(row["ci95_steps"] or 0.0))

    fig, ax = plt.subplots(figsize=(10, 6.4))
    for point, (episode, mean, half) in curves.items():
        color = "black" if points[point]["method"] != "irl" else None
        (line,) = ax.plot(episode, mean, label=label(points[point]), color=color, lw=1.8)
        low = [m - h for m, h in zip(mean, half)]
        high = [m + h for m, h in zip(mean, half)]
        ax.fill_between(episode, low, high, color=line.get_color(), alpha=0.15, lw=0)
    ax.set_yscale("log")
    ax.set_xlabel("episode")
    ax.set_ylabel("actions per episode (log scale)")
    ax.set_title(
        "Fig. 13: actions per episode by probability of feedback L (C = 1)\n"
        f"{reading} reading; mean over {runs} runs; shaded: 95 % confidence interval"
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    fig.savefig(target, dpi=110)
    print(f"wrote {target} ({len(curves)} curves, {runs} runs)")


if __name__ == "__main__":
    main()
