"""``activegrasp train``: the grasp model (encoder, success classifier, MDN prior) on datasets."""

from __future__ import annotations

from activegrasp.cli import _args

HELP = "train the grasp model (encoder, success classifier, MDN prior) on datasets"


def add_arguments(p) -> None:
    pi, pf = _args.positive_int, _args.positive_float
    p.add_argument("--data", action="append", required=True, help="dataset file (.h5); repeat for several")
    p.add_argument("--out", required=True, help="model file (.pt); curves, plot and metrics are written beside it")
    p.add_argument("--epochs", type=pi, default=90, help="epochs of the classifier and the prior (default 90)")
    p.add_argument("--batch-size", type=pi, default=128, help="classifier batch (default 128)")
    p.add_argument("--prior-batch-size", type=pi, default=64, help="MDN batch (default 64)")
    p.add_argument("--lr", type=pf, default=1e-3, help="classifier learning rate (default 1e-3, /10 at 1/3 and 2/3)")
    p.add_argument("--prior-lr", type=pf, default=1e-3, help="MDN learning rate (default 1e-3)")
    p.add_argument("--ae-epochs", type=_args.nonneg_int, default=30, help="autoencoder pre-training epochs (default 30)")
    p.add_argument("--ae-lr", type=pf, default=1e-3)
    p.add_argument("--encoder", default=None, help="reuse the frozen encoder of this model file instead of pre-training")
    p.add_argument("--heldout-fraction", type=_args.finite_float, default=0.2, help="share of objects held out (default 0.2)")
    p.add_argument("--heldout-objects", default="", help="comma-separated held-out objects (overrides the fraction)")
    p.add_argument("--class-weight", default="none", choices=["none", "balanced"])
    p.add_argument("--prior-data", default="success", choices=["all", "success"], help="grasps the prior is fitted to (default success)")
    p.add_argument("--ensemble", type=_args.count(64), default=5, metavar="K",
                   help="success classifiers on the shared encoder and prior, each on its own bootstrap resample "
                        "(default 5; 1: the paper's one network)")
    p.add_argument("--no-bootstrap", action="store_true", help="every ensemble member fits all the training grasps")
    p.add_argument("--random-prior-scale", type=_args.nonneg_float, default=0.0, metavar="BETA",
                   help="each member's logit plus BETA times a fixed random network's (randomized prior functions, "
                        "Osband et al. 2018; default 0: none)")
    p.add_argument("--exclude-infeasible", action="store_true", help="leave colliding preshapes out of training")
    _args.device(p)
    _args.common(p)


def run(args) -> dict:
    from activegrasp.training import TrainConfig, train_model

    config = TrainConfig(
        epochs=args.epochs, batch_size=args.batch_size, prior_batch_size=args.prior_batch_size, lr=args.lr,
        prior_lr=args.prior_lr, ae_epochs=args.ae_epochs, ae_lr=args.ae_lr, heldout_fraction=args.heldout_fraction,
        heldout_objects=tuple(s for s in args.heldout_objects.split(",") if s), class_weight=args.class_weight,
        prior_data=args.prior_data, include_infeasible=not args.exclude_infeasible, ensemble=args.ensemble,
        bootstrap=not args.no_bootstrap, random_prior_scale=args.random_prior_scale, seed=args.seed, device=args.device,
    )
    return train_model(args.data, args.out, config, encoder=args.encoder, quiet=args.quiet)


def human(r: dict) -> str:
    keys = ("roc_auc", "accuracy", "brier", "ece", "mdn_nll")
    lines = [f"model {r['model']}, {r['kind']} of {r['n_members']} ({r['n_train_grasps']} training grasps on {len(r['train_objects'])} objects, "
             f"{r['n_heldout_grasps']} held-out grasps on {len(r['heldout_objects'])} objects) in {r['wall_time_s']:.1f} s"]
    for split in ("train", "heldout"):
        if f"{split}.n" in r:
            lines.append(f"  {split:8s} " + "  ".join(f"{k} {r[f'{split}.{k}']:.3f}" for k in keys))
    lines.append(f"  curves: {r['curves_csv']}, {r['curves_png']}")
    return "\n".join(lines)
