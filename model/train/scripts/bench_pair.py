"""Compares two `amp-model` binaries' speed on one shape, run back to back in alternating order.

    python3 model/train/scripts/bench_pair.py OLD NEW [ROUNDS] [-- BENCH ARGS...]

Each round runs `OLD bench ... --json` and `NEW bench ... --json` (the order alternates, so a
drift of the machine's load falls on both), and prints per shape the median of the rounds'
new/old ratios of the whole decode, a step and the prefill, with their quartiles, and the
new/old ratio of the bench processes' CPU time (user + system), which other tenants of a shared
machine disturb less than wall time. The default shape is a full scene: `--configs small
--devices flex --polylines 256 --batches 1 --runs 3`.
"""

import json
import os
import statistics
import subprocess
import sys

DEFAULT = ["--configs", "small", "--devices", "flex", "--polylines", "256", "--batches", "1", "--runs", "3"]


def run(binary, args):
    """One bench process: its JSON documents and its CPU seconds."""
    process = subprocess.Popen([binary, "bench", *args, "--json"], stdout=subprocess.PIPE, text=True)
    out = process.stdout.read()
    _, status, usage = os.wait4(process.pid, 0)
    if status != 0:
        sys.exit(f"{binary} bench {' '.join(args)} failed with status {status}")
    return json.loads(out), usage.ru_utime + usage.ru_stime


def figures(documents):
    """Per shape (focal agents, modes, tokens, scenes in flight): whole, step and prefill, ms."""
    out = {}
    for d in documents:
        for b in d["batches"]:
            shape = f'{d["focal_agents"]} focal x {d["decode_modes"]} modes x {d["horizon_tokens"]} tokens, {b["scenes"]} in flight'
            out[shape] = {"whole": b["whole"]["median_ms"], "step": b["step"]["median_ms"], "prefill": d["prefill"]["median_ms"]}
    return out


def summary(ratios):
    """Median and quartiles of a list of ratios."""
    if len(ratios) < 2:
        return f"{ratios[0]:.3f}"
    low, _, high = statistics.quantiles(ratios, n=4)
    return f"{statistics.median(ratios):.3f} (quartiles {low:.3f}-{high:.3f})"


def main():
    argv = sys.argv[1:]
    bench = DEFAULT
    if "--" in argv:
        bench = argv[argv.index("--") + 1 :]
        argv = argv[: argv.index("--")]
    if len(argv) not in (2, 3):
        sys.exit(__doc__)
    binaries = {"old": argv[0], "new": argv[1]}
    rounds = int(argv[2]) if len(argv) == 3 else 8
    ratios, cpu = {}, {"old": [], "new": []}
    for r in range(rounds):
        got = {}
        for name in ("old", "new") if r % 2 == 0 else ("new", "old"):
            documents, seconds = run(binaries[name], bench)
            got[name] = figures(documents)
            cpu[name].append(seconds)
        for shape, new in got["new"].items():
            for figure, value in new.items():
                ratios.setdefault(shape, {}).setdefault(figure, []).append(value / got["old"][shape][figure])
    for shape, by_figure in ratios.items():
        print(shape)
        for figure, values in by_figure.items():
            print(f"  {figure}: new/old {summary(values)}, {len(values)} rounds")
    old, new = statistics.median(cpu["old"]), statistics.median(cpu["new"])
    print(f"CPU time per bench process: old {old:.2f} s, new {new:.2f} s, new/old {new / old:.3f}")


if __name__ == "__main__":
    main()
