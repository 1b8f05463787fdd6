#!/usr/bin/env python3
"""Table II's shape from ``scripts/table2.sh``'s outputs: ``table2_summary.py OUT``.

Reads ``OUT/table2.csv`` and the ``OUT/<task>/<policy>-<mode>.eval.json`` files it names
and prints, as Markdown: per policy and demonstration mode, the success over 20 seeds on
each task and overall, the contact losses and the measured joints' mean RMS jerk; then
the jerk of the action-velocity policy against ACT on the seeds where both succeeded
(a policy whose chunks are refused holds the arm still, which lowers its jerk, so the
jerk over all seeds alone would favour the policy that fails).
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

POLICIES = {"act": "ACT", "act_velocity": "action-velocity"}
MODES = {"coupled": "velocity-coupled", "position_only": "position-only"}
TASK_ORDER = ("drawer", "lamp", "toilet-lid")


def main() -> None:
    out = Path(sys.argv[1])
    rows = list(csv.DictReader((out / "table2.csv").open()))
    # The paper's order, whatever order the cells were run in.
    present = list(dict.fromkeys(r["task"] for r in rows))
    tasks = [t for t in TASK_ORDER if t in present] + [t for t in present if t not in TASK_ORDER]
    evals = {}
    for r in rows:
        (report,) = json.loads((out / r["task"] / f"{r['policy']}-{r['demonstrations']}.eval.json").read_text())
        evals[(r["task"], r["policy"], r["demonstrations"])] = report
    print("| policy | demonstrations | " + " | ".join(tasks) + " | overall | contact losses | mean RMS jerk, rad/s³ | chunks refused |")
    print("|---|---|" + "---|" * (len(tasks) + 4))
    for mode in MODES:
        for policy in POLICIES:
            cells, wins, runs, losses, jerks, refused, submitted = [], 0, 0, 0, [], 0, 0
            for task in tasks:
                e = evals.get((task, policy, mode))
                if e is None:
                    cells.append("–")
                    continue
                s = e["summary"]
                cells.append(f"{s['successes']}/{s['runs']}")
                wins += s["successes"]
                runs += s["runs"]
                losses += s["contact_losses"]
                jerks.append(s["mean_rms_jerk_rad_s3"])
                refused += s["chunks_rejected"]
                submitted += s["chunks_submitted"]
            if not runs:
                continue
            overall = f"{wins}/{runs} ({100 * wins / runs:.0f} %)"
            jerk = " / ".join(f"{j:.0f}" for j in jerks)
            print(
                f"| {POLICIES[policy]} | {MODES[mode]} | " + " | ".join(cells)
                + f" | {overall} | {losses} | {jerk} | {100 * refused / max(submitted, 1):.0f} % |"
            )
    print()
    print("Jerk on the seeds where both policies succeeded (action-velocity / ACT, rad/s³):")
    print()
    print("| demonstrations | " + " | ".join(tasks) + " |")
    print("|---|" + "---|" * len(tasks))
    for mode in MODES:
        cells = []
        for task in tasks:
            av, act = evals.get((task, "act_velocity", mode)), evals.get((task, "act", mode))
            if av is None or act is None:
                cells.append("–")
                continue
            a = {r["seed"]: r for r in av["rows"]}
            b = {r["seed"]: r for r in act["rows"]}
            both = [s for s in a if s in b and a[s]["success"] and b[s]["success"]]
            if not both:
                cells.append("no common success")
                continue
            ja = sum(a[s]["rms_jerk_rad_s3"] for s in both) / len(both)
            jb = sum(b[s]["rms_jerk_rad_s3"] for s in both) / len(both)
            cells.append(f"{ja:.0f} / {jb:.0f} ({len(both)} seeds)")
        print(f"| {MODES[mode]} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
