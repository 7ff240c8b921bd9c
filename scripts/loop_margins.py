#!/usr/bin/env python3
"""Margins of predictive's horizontal loop over the drones of trial runs (docs/control.md, "Margins").

Each record of `autoland trials --json` holds its drawn drone (the identification block's truths)
and what the station identified. Printed, per file: a Markdown row of the worst, 5th-percentile
and median phase and gain margins over the drones, flown as the station flew them (identified,
scheduled) and as the configured drone would have flown them (no identification).

    .venv/bin/python scripts/loop_margins.py field.json default.json [--config mine.yaml]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from autoland.params import load_config
from autoland.trials.margins import drone_loop, summarise


def _row(name: str, label: str, summary) -> str:
    pm, gm, wc = summary.phase_margin_deg, summary.gain_margin_db, summary.crossover_rad_s
    if summary.unstable == summary.drones:  # no stable drone: nothing to rank
        return f"| {name} | {label} | {summary.drones} | {summary.unstable} | – | – | – |"
    return (f"| {name} | {label} | {summary.drones} | {summary.unstable} | {pm[0]:.0f}° / {pm[1]:.0f}° / {pm[2]:.0f}° "
            f"| {gm[0]:.1f} / {gm[1]:.1f} / {gm[2]:.1f} dB | {wc[0]:.2f}–{wc[1]:.2f} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="autoland trials --json files")
    parser.add_argument("--config", type=Path, default=None, help="the user YAML the trials ran with")
    args = parser.parse_args(argv)
    config = load_config(args.config)
    print("| run | drone flown | drones | unstable | phase margin worst / p5 / median "
          "| gain margin worst / p5 / median | crossover rad/s |")
    print("|---|---|---|---|---|---|---|")
    for path in args.runs:
        try:
            records = [r for r in json.loads(path.read_text())["trials"] if r.get("strategy") == "predictive"]
            for identified, label in ((True, "identified, scheduled"), (False, "configured, not identified")):
                summary = summarise(drone_loop(r, config, identified=identified) for r in records)
                print(_row(path.stem, label, summary))
        except (OSError, KeyError, ValueError) as error:  # JSONDecodeError and MarginsInputError are ValueErrors
            print(f"{path}: {error}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
