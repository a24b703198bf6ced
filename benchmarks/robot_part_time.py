"""A paper-scale seed part in the robot world against the same part in the floating world (issue 48's target: at
most 1.5x), from the two parts' own stage records: the wall time of each stage kind and of the whole part, the
robot's over the floating's, and the time of the one stage that does the same work in both (the initial model's
autoencoder, on the same scenes' grids) as a check of the machine's speed during each. The parts must be of the
same experiment settings but for the robot, of one src tree and from one machine (the records say; refused
otherwise: machines differ by more than the ratio sought). More pairs, run in the order robot, floating, floating,
robot (ABBA, so that a drift of the machine's speed cancels), pool: the ratio of the summed times, and at equal speed
the ratio of the parts' times each over its own autoencoder's.

    python benchmarks/robot_part_time.py ROBOT_PART FLOATING_PART [ROBOT_PART FLOATING_PART ...] --out FILE.json
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

from _common import write

TARGET = 1.5
SAME = ("scale", "recipe", "seeds", "encoders", "objects_dir", "part", "initial_sets", "poses", "test_objects")


def _part(folder: Path) -> tuple[dict, dict]:
    meta = json.loads((folder / "experiment.json").read_text())
    stages = json.loads((folder / "stages.json").read_text())
    return meta["config"], stages


def _by_kind(stages: dict) -> dict[str, float]:
    out: dict[str, float] = defaultdict(float)
    for rec in stages.values():
        if isinstance(rec, dict) and rec.get("wall_time_s") is not None and rec.get("kind") and "reused_from" not in rec:
            out[rec["kind"]] += float(rec["wall_time_s"])
    return dict(out)


def _pair(robot: Path, floating: Path) -> dict:
    """One robot part against the same part in the floating world: times by kind, the ratio, the same-work check."""
    (rc, rs), (fc, fs) = _part(robot), _part(floating)
    if not rc.get("robot") or fc.get("robot"):
        raise SystemExit("give each robot world's part first, then its floating world's")
    differ = [k for k in SAME if rc.get(k) != fc.get(k)]
    if differ:
        raise SystemExit(f"the parts differ in {', '.join(differ)}: not the same part in two worlds")
    trees = {rec["code"]["src_tree"] for s in (rs, fs) for rec in s.values() if isinstance(rec, dict) and "code" in rec}
    machines = {rec["machine"] for s in (rs, fs) for rec in s.values() if isinstance(rec, dict) and "machine" in rec
                and isinstance(rec["machine"], str)}
    if len(trees) != 1 or len(machines) != 1:
        raise SystemExit(f"the parts ran from {len(trees)} src trees on {len(machines)} machines: one of each is needed")
    r, f = _by_kind(rs), _by_kind(fs)
    kinds = sorted(set(r) | set(f))
    ratio = {k: round(r[k] / f[k], 3) if f.get(k) and k in r else None for k in kinds}
    total_r, total_f = sum(r.values()), sum(f.values())
    result = {"robot_part": str(robot.resolve()), "floating_part": str(floating.resolve()),
              "part": rc.get("part"), "recipe": rc.get("recipe"), "robot": rc["robot"], "src_tree": trees.pop(),
              "machine_key": machines.pop(), "robot_s": {k: round(v, 1) for k, v in r.items()},
              "floating_s": {k: round(v, 1) for k, v in f.items()}, "ratio_by_kind": ratio,
              "robot_total_s": round(total_r, 1), "floating_total_s": round(total_f, 1),
              "ratio": round(total_r / total_f, 3), "target": TARGET}
    # the same work in both parts: the initial model's autoencoder trains on the same scenes' grids (a scene seed
    # gives both worlds the same scene), so its time says how fast the machine ran during each part
    ae_r, ae_f = (s.get("initial_s0", {}).get("autoencoder_time_s") for s in (rs, fs))
    if ae_r and ae_f:
        result["same_work"] = {"stage": "initial_s0 autoencoder", "robot_s": ae_r, "floating_s": ae_f,
                               "floating_over_robot": round(ae_f / ae_r, 3)}
        result["ratio_at_equal_speed"] = round(total_r / total_f * ae_f / ae_r, 3)
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("parts", nargs="+", metavar="PART", help="a robot part, then the same part in the floating world; "
                    "more such pairs to pool (run ABBA)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    if len(args.parts) % 2:
        raise SystemExit("give the parts in pairs: a robot part, then the same part in the floating world")
    if len({Path(a).resolve() for a in args.parts}) != len(args.parts):
        raise SystemExit("a part is given twice: each pair is two parts of its own")
    pairs = [_pair(Path(a), Path(b)) for a, b in zip(args.parts[::2], args.parts[1::2], strict=True)]
    if len({(p["src_tree"], p["machine_key"], p["recipe"], p["robot"]) for p in pairs}) != 1:
        raise SystemExit("the pairs ran from other code, machines, recipes or robots: pool pairs of one experiment")
    result = dict(pairs[0])
    if len(pairs) > 1:
        total_r, total_f = (sum(p[k] for p in pairs) for k in ("robot_total_s", "floating_total_s"))
        result = {"pairs": pairs, "part": pairs[0]["part"], "recipe": pairs[0]["recipe"], "robot": pairs[0]["robot"],
                  "src_tree": pairs[0]["src_tree"], "machine_key": pairs[0]["machine_key"],
                  "robot_total_s": round(total_r, 1), "floating_total_s": round(total_f, 1),
                  "ratio": round(total_r / total_f, 3), "target": TARGET}
        if all("same_work" in p for p in pairs):  # each part's time in units of its own same work
            norm_r = sum(p["robot_total_s"] / p["same_work"]["robot_s"] for p in pairs)
            norm_f = sum(p["floating_total_s"] / p["same_work"]["floating_s"] for p in pairs)
            result["ratio_at_equal_speed"] = round(norm_r / norm_f, 3)
    worst = max(result["ratio"], result.get("ratio_at_equal_speed", 0.0))
    result["met"] = worst <= TARGET  # on the raw ratio and, where there is one, the speed-corrected one
    for p in pairs:
        print(f"robot {p['robot_total_s'] / 60:.1f} min, floating {p['floating_total_s'] / 60:.1f} min: {p['ratio']:.2f}x"
              + (f"; the same work ran {p['same_work']['floating_over_robot']:.2f}x as long in the floating part, so "
                 f"{p['ratio_at_equal_speed']:.2f}x at equal machine speed" if "same_work" in p else ""))
    print(f"{'pooled over ' + str(len(pairs)) + ' pairs: ' if len(pairs) > 1 else ''}{result['ratio']:.2f}x"
          + (f", {result['ratio_at_equal_speed']:.2f}x at equal machine speed" if "ratio_at_equal_speed" in result else "")
          + f" (target {TARGET}x: {'met' if result['met'] else 'not met'})")
    write(args.out, result)


if __name__ == "__main__":
    main()
