"""A teacher of your own, in process: a Python function that advises an interactive-RL
apprentice through the same engine as external advisors (`--advisor external`). This one knows
the shortest way to the goal (breadth-first search over irlab's transition table) and, like a
person, is sometimes wrong and sometimes stays silent.

    python3 python/examples/advisor.py [--runs 50] [--episodes 100]
"""

import argparse
from collections import deque

import numpy as np

import irlab
import irlab.gym

parser = argparse.ArgumentParser()
parser.add_argument("--runs", type=int, default=50)
parser.add_argument("--episodes", type=int, default=100)
args = parser.parse_args()

next_state, _, _ = irlab.gym.tables()
# Actions from each state to the final state 45, by breadth-first search backwards.
distance = {45: 0}
queue = deque([45])
while queue:
    target = queue.popleft()
    for s in range(45):
        if s not in distance and target in next_state[s]:
            distance[s] = distance[target] + 1
            queue.append(s)

rng = np.random.default_rng(0)


def teacher(question):
    """question.state, .afforded, .proposed (and .run, .episode, .step, .description)."""
    if rng.random() < 0.2:
        return None  # no advice this time
    best = min(question.afforded, key=lambda a: distance.get(next_state[question.state][a], 99))
    if rng.random() < 0.1:
        return int(rng.choice(question.afforded))  # a mistake
    return None if best == question.proposed else int(best)


advised = irlab.run("irl", runs=args.runs, episodes=args.episodes, feedback=0.3, advisor=teacher)
alone = irlab.run("aff", runs=args.runs, episodes=args.episodes)
print(advised.summary["advice"])
for label, result in [("with the teacher", advised), ("alone (aff)", alone)]:
    e = result.episodes
    print(f"{label:>17}: episode 1 {e['mean_steps'][0]:.0f} actions, "
          f"episodes 1-10 {e['mean_steps'][:10].mean():.1f}, last 10 {e['mean_steps'][-10:].mean():.1f}")
