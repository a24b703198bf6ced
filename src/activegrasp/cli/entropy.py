"""``activegrasp entropy``: diversity of a grasp set (Gaussian-fit differential entropy, paper Tables II-III)."""

from __future__ import annotations

from activegrasp.cli import _args

HELP = "differential entropy of the grasps of a dataset (14-D configurations, 6-D palm poses, 8-D joints)"


def add_arguments(p) -> None:
    p.add_argument("--data", required=True, help="dataset file (.h5)")
    p.add_argument("--reference", default=None, help="a reference dataset (e.g. heuristic grasps): random subsets of the same size")
    p.add_argument("--subsets", type=_args.count(1000), default=4, help="reference subsets (default 4, the paper's)")
    _args.common(p)


def run(args) -> dict:
    from activegrasp.evaluation.entropy import entropy_table, read_configs

    data = read_configs(args.data)
    ref = read_configs(args.reference) if args.reference else None
    return {"data_file": args.data, "reference_file": args.reference,
            **entropy_table(data, ref, subsets=args.subsets, seed=args.seed)}


def human(r: dict) -> str:
    lines = [f"{'set':12s} {'config (14-D)':>16s} {'palm pose (6-D)':>16s} {'joints (8-D)':>16s}",
             f"{'data':12s} " + " ".join(f"{r['data'][b]:16.2f}" for b in ("config", "palm_pose", "joints")) + f"   (n = {r['n']})"]
    if "reference" in r:
        lines.append(f"{'reference':12s} " + " ".join(f"{r['reference'][b]['mean']:9.2f} ± {r['reference'][b]['std']:4.2f}"
                                                    for b in ("config", "palm_pose", "joints")) + f"   ({len(r['reference']['config']['subsets'])} subsets of {r['n']})")
    lines.append("marginal entropy per dimension [nats]:")
    lines.append("  " + " ".join(f"{k}={v:.2f}" for k, v in r["data_marginal"].items()))
    if "reference_marginal" in r:
        lines.append("  reference: " + " ".join(f"{k}={v:.2f}" for k, v in r["reference_marginal"].items()))
    return "\n".join(lines)
