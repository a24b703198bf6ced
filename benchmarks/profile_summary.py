"""Where a running stage's time goes, from a py-spy sample file: the share of the driver's and the workers'
samples in each part (planning, training, perception, simulation, saving, waiting, other).

    py-spy record --pid PID --duration 60 --rate 20 --format raw --subprocesses --nonblocking --output raw.txt
    python benchmarks/profile_summary.py raw.txt [--out profile.json]

A sample is classified by the first of these that its stack holds (innermost activegrasp frames decide):
planning (the MAP optimiser and the arms), training (head updates, the autoencoder), saving (checkpoints),
perception (camera, perception), simulation (trials, settling); a driver sample in none of them with a
wait or a selector innermost is waiting; the rest is other (named by its innermost activegrasp frame).
"""

from __future__ import annotations

import argparse
import json
from collections import Counter, defaultdict
from pathlib import Path

PARTS = (
    ("planning", ("map_inference.py", "arms.py", "arm_bald.py", "arm_thompson.py", "model_planner.py")),
    ("training", ("heads.py", "schedule.py", "autoencoder.py", "_update_round")),
    ("saving", ("save_model", "encoder_digest")),
    ("perception", ("camera.py", "perception/", "observe")),
    ("simulation", ("trial.py", "scene.py", "settle")),
)


def classify(frames: list[str]) -> str:
    stack = ";".join(frames)
    for part, marks in PARTS:
        if any(m in stack for m in marks):
            return part
    leaf = frames[-1]
    if any(w in leaf for w in ("wait", "select", "acquire", "sleep")):
        return "waiting"
    ours = [f for f in frames if "activegrasp/" in f]
    return "other: " + (ours[-1] if ours else leaf)[:90]


def summarise(path: Path) -> dict:
    by: dict[str, Counter] = defaultdict(Counter)
    for line in path.read_text().splitlines():
        stack, _, count = line.rstrip().rpartition(" ")
        if not stack or not count.isdigit():
            continue
        frames = stack.split(";")
        who = "worker" if len(frames) > 1 and frames[1].startswith("process ") else "driver"
        by[who][classify(frames)] += int(count)
    out = {}
    for who, c in by.items():
        n = sum(c.values())
        out[who] = {"samples": n, "share": {k: round(v / n, 3) for k, v in c.most_common(12)}}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("raw", type=Path, help="a py-spy --format raw sample file")
    ap.add_argument("--out", type=Path, default=None, help="write the summary as JSON here")
    ap.add_argument("--profiled", default="", help="what was sampled (stage, folder, the run's commit), kept in the JSON")
    args = ap.parse_args()
    res = summarise(args.raw)
    for who, r in res.items():
        print(f"{who}: {r['samples']} samples")
        for k, v in r["share"].items():
            print(f"  {100 * v:5.1f} %  {k}")
    if args.out:
        from activegrasp.provenance import provenance

        args.out.write_text(json.dumps({"source": str(args.raw), "profiled": args.profiled, "provenance": provenance(), **res}, indent=1))


if __name__ == "__main__":
    main()
