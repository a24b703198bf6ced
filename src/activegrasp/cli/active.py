"""``activegrasp active``: active grasp learning (Algorithm 1) from a trained model, resumable."""

from __future__ import annotations

import math
from pathlib import Path

from activegrasp.cli import _args

HELP = "active grasp learning (UCB bandit over the query arms, online updates), resumable"


def add_arguments(p) -> None:
    pi = _args.positive_int
    p.add_argument("--model", required=True, help="the initial model (.pt), trained on heuristic data")
    p.add_argument("--data", action="append", required=True, help="heuristic dataset(s) for the every-K-th full update")
    p.add_argument("--out", required=True, help="run folder (created; an existing one of the same run is resumed)")
    p.add_argument("--objects", default="train", help="objects queried (default: the training set)")
    p.add_argument("--rounds", type=_args.count(100_000), default=128, help="N rounds (default 128)")
    p.add_argument("--queries-per-round", type=_args.count(10_000), default=16, help="M queries per round (default 16)")
    p.add_argument("--full-update-every", type=pi, default=4, help="K: every K-th round updates on all data (default 4)")
    p.add_argument("--epochs", type=pi, default=5, help="E epochs per update (default 5)")
    p.add_argument("--lr", type=_args.positive_float, default=1e-5, help="learning rate of the updates (default 1e-5)")
    p.add_argument("--batch-size", type=pi, default=16, help="batch of the updates (default 16)")
    from activegrasp.active import registry
    from activegrasp.active.recipes import DEFAULT, RECIPES, recipes_help

    p.add_argument("--recipe", default=DEFAULT, choices=list(RECIPES),
                   help=recipes_help() + "; with paper, --epochs, --lr and --batch-size are its update's")
    p.add_argument("--final-fit", default=None, choices=["online", "fresh"],
                   help="the final model: the last round's heads (online, every recipe's default) or fitted from scratch as "
                        "--model was (its settings, seed, encoder, held-out objects) on --data plus the run's labels (fresh: "
                        "what the queries are worth as data, against passive models fitted the same way)")
    p.add_argument("--plan-ahead", default=None, choices=["on", "off"],
                   help="plan round r + 1 with the model before round r's update, while that update runs (both cores busy; "
                        "rewards paid with the labels only, so not --recipe paper); default: the recipe's")
    p.add_argument("--arms", default=None, help="comma-separated arms (default: the recipe's); registered: "
                                                + ", ".join(registry.names()))
    p.add_argument("--strategy", default=None, choices=list(registry.strategies()),
                   help="ucb, round-robin, random, one arm alone or a mixture (default: the recipe's; uncertainty+success for "
                        "ensemble-uncertainty, ucb for the others)")
    p.add_argument("--ucb-c", type=_args.nonneg_float, default=math.sqrt(2), help="UCB exploration constant (default sqrt 2)")
    p.add_argument("--squash-base", type=_args.positive_float, default=None, help="reward squash 1/(1+base^-x) (default: ArmConfig)")
    p.add_argument("--success-offset", type=_args.finite_float, default=0.35)
    p.add_argument("--uncertainty-offset", type=_args.finite_float, default=-0.05)
    p.add_argument("--explore-offset", type=_args.finite_float, default=0.6)
    p.add_argument("--object-every", type=pi, default=5, help="queries per object before a new one (default 5)")
    _args.objects_dir(p)
    _args.robot(p)
    _args.map_options(p)
    _args.device(p)
    _args.common(p, workers=True)


def run(args) -> dict:
    from activegrasp.active import ActiveConfig, ArmConfig, SimOracle, run_active

    arms = ArmConfig(**({"squash_base": args.squash_base} if args.squash_base else {}), success_offset=args.success_offset,
                     uncertainty_offset=args.uncertainty_offset, explore_offset=args.explore_offset)
    objects_dir = str(Path(args.objects_dir).resolve()) if args.objects_dir else None
    arm_names = None
    if args.arms is not None:
        arm_names = tuple(a.strip() for a in args.arms.split(","))
        if not all(arm_names) or len(set(arm_names)) != len(arm_names):
            from activegrasp.errors import InputError

            raise InputError(f"--arms {args.arms!r}: give distinct arm names separated by single commas")
    config = ActiveConfig(objects=_args.selected_objects(args), rounds=args.rounds, queries_per_round=args.queries_per_round,
                          full_update_every=args.full_update_every, epochs=args.epochs, lr=args.lr, batch_size=args.batch_size,
                          strategy=args.strategy, ucb_c=args.ucb_c, object_every=args.object_every, seed=args.seed,
                          objects_dir=objects_dir, arms=arms, map=_args.map_config(args, args.model), recipe=args.recipe, arm_names=arm_names,
                          recipe_changes=_recipe_changes(args), **_args.robot_settings(args))
    with SimOracle(config.setup, workers=args.workers, cache_dir=args.cache_dir, backend=_args.backend(args)) as oracle:
        return run_active(config, args.model, args.data, args.out, oracle, quiet=args.quiet, device=args.device)


def _recipe_changes(args) -> dict:
    changes = {"final_fit": args.final_fit} if args.final_fit else {}
    if args.plan_ahead is not None:
        changes["plan_ahead"] = args.plan_ahead == "on"
    return changes


def human(r: dict) -> str:
    lines = [f"active run {r['out']}: {r['n_queries']} queries ({r['recipe']} recipe, {r['strategy']}), query success "
             f"{r['query_success_rate']:.1%}, {r['infeasible_share'] or 0:.1%} without a free grasp, final model {r['final_model']}",
             f"  {'arm':16s} {'pulls':>6s} {'mean reward':>12s} {'query time [s]':>15s} {'success':>8s}"]
    for a, s in r["arms"].items():
        if s["pulls"]:
            lines.append(f"  {a:16s} {s['pulls']:6d} {s['mean_reward']:12.3f} {s['mean_query_time_s']:15.3f} {s['query_success_rate']:8.1%}")
        else:
            lines.append(f"  {a:16s} {0:6d}")
    return "\n".join(lines)
