#!/usr/bin/env python3
"""Lock-step trial speed per core, for one or more checkouts side by side in one run.

Each checkout (`--tree DIR`, default: this one) runs the same seeded trials on one core (one
process, `workers=1`) after a warm-up trial; rounds alternate between the checkouts so that a
machine whose load changes weighs on each alike. Printed: simulated seconds per wall second of
every strategy and checkout (the sum over trials and rounds of `sim_time_s` over `wall_s`; and over
the process's CPU time per trial, steadier on a shared machine), and whether the per-trial records
(all but `wall_s`) are equal across checkouts.

    .venv/bin/python scripts/trials_speed.py --tree OLD_CHECKOUT --tree . --trials 2 --rounds 2

A checkout of an older commit: `git worktree add DIR COMMIT` (or `git archive COMMIT | tar -x -C DIR`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# Run inside each checkout (its own autoland on sys.path): one warm-up trial, then the trials.
_CHILD = """
import json, sys, time
import cv2
from autoland.params import load_config
from autoland.trials.runner import run_trials
cv2.setNumThreads(1)
strategies, trials, seed = sys.argv[1].split(","), int(sys.argv[2]), int(sys.argv[3])
config = load_config()
run_trials(config, strategies[:1], 1, seed=seed + 1, workers=1)  # caches, lazy imports
cpu = {}
def on_result(record, last=[time.process_time()]):
    now = time.process_time()
    cpu[record["strategy"], record["index"]] = now - last[0]
    last[0] = now
records = run_trials(config, strategies, trials, seed=seed, workers=1, on_result=on_result)
json.dump([dict(r, cpu_s=cpu[r["strategy"], r["index"]]) for r in records], sys.stdout)
"""


def run_tree(tree: Path, strategies: list[str], trials: int, seed: int) -> list[dict]:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, ",".join(strategies), str(trials), str(seed)],
        cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)}, check=True, capture_output=True, text=True,
    )
    return json.loads(out.stdout)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", action="append", type=Path, help="a checkout (repeat; default: this one)")
    parser.add_argument("--strategy", default="predictive,slicing,px4")
    parser.add_argument("--trials", type=int, default=2, help="trials per strategy and round")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    trees = [t.resolve() for t in (args.tree or [REPO])]
    strategies = args.strategy.split(",")
    sim = {(t, s): 0.0 for t in trees for s in strategies}
    wall = dict.fromkeys(sim, 0.0)
    cpu = dict.fromkeys(sim, 0.0)
    records: dict[Path, list[dict]] = {}
    for _ in range(args.rounds):
        for tree in trees:
            got = run_tree(tree, strategies, args.trials, args.seed)
            for record in got:
                sim[tree, record["strategy"]] += record["outcome"]["sim_time_s"]
                wall[tree, record["strategy"]] += record["wall_s"]
                cpu[tree, record["strategy"]] += record["cpu_s"]
            records[tree] = [{k: v for k, v in r.items() if k not in ("wall_s", "cpu_s")} for r in got]
    print("sim s per wall s / per CPU s")
    print("| strategy | " + " | ".join(str(t) for t in trees) + " |")
    print("|---|" + "---:|" * len(trees))
    for strategy in [*strategies, "all"]:
        names = strategies if strategy == "all" else [strategy]
        cells = []
        for t in trees:
            simulated = sum(sim[t, s] for s in names)
            cells.append(f"x{simulated / sum(wall[t, s] for s in names):.1f} / "
                         f"x{simulated / sum(cpu[t, s] for s in names):.1f}")
        print(f"| {strategy} | " + " | ".join(cells) + " |")
    first = records[trees[0]]
    equal = all(records[t] == first for t in trees)
    print(f"per-trial records equal across checkouts: {equal} ({len(first)} records each)")
    return 0 if equal else 1


if __name__ == "__main__":
    raise SystemExit(main())
