#!/usr/bin/env python3
"""95% bootstrap intervals of sim-agents metrics over scenes, from `amp-model metrics
--sim-agents --json` outputs: the mean of A and, with B, the paired mean difference A - B.

    python3 model/train/scripts/sim_agents_intervals.py A.json [B.json] [--field metametric]
        [--resamples 2000] [--seed 0]

--field is a per-scenario field (`metametric`, `simulated_collision_rate`, ...) or `interactive`
(the interactive bucket: the weighted mean of the distance, collision and time-to-collision
likelihoods with the 2025 configuration's weights). Scenes are resampled with replacement; the
interval is the 2.5th and 97.5th percentiles of the resampled means.
"""

import argparse
import json
import random

INTERACTIVE = {
    "distance_to_nearest_object_likelihood": 0.1,
    "collision_indication_likelihood": 0.25,
    "time_to_collision_likelihood": 0.1,
}


def per_scene(path, field):
    with open(path) as f:
        scenarios = json.load(f)["scenarios"]
    if field == "interactive":
        total = sum(INTERACTIVE.values())
        pick = lambda s: sum(w * s[k] for k, w in INTERACTIVE.items()) / total
    else:
        pick = lambda s: s[field]
    return {s["scenario_id"]: pick(s) for s in scenarios}


def interval(values, resamples, seed):
    rng = random.Random(seed)
    means = sorted(
        sum(rng.choice(values) for _ in values) / len(values) for _ in range(resamples)
    )
    return means[int(0.025 * resamples)], means[int(0.975 * resamples) - 1]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a")
    parser.add_argument("b", nargs="?")
    parser.add_argument("--field", default="metametric")
    parser.add_argument("--resamples", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    a = per_scene(args.a, args.field)
    values = list(a.values())
    low, high = interval(values, args.resamples, args.seed)
    print(f"{args.field} of {args.a}: {sum(values) / len(values):.4f} [{low:.4f}, {high:.4f}]")
    if args.b:
        b = per_scene(args.b, args.field)
        if set(a) != set(b):
            raise SystemExit(f"{args.a} and {args.b} score different scenarios")
        diffs = [a[s] - b[s] for s in a]
        low, high = interval(diffs, args.resamples, args.seed)
        print(f"paired difference A - B: {sum(diffs) / len(diffs):.4f} [{low:.4f}, {high:.4f}]")


if __name__ == "__main__":
    main()
