"""What the report's sections share: the folder's records (read once, a damaged file named), the markdown and
the figures being written, the paper's numbers, one colour per method, and the pooled rates and paired
differences every section computes the same way."""

from __future__ import annotations

import math
from pathlib import Path

from activegrasp.experiment.layout import (
    Layout,
    records,
)
from activegrasp.experiment.reading import read_json
from activegrasp.jsonl import read_jsonl
from activegrasp.metrics import cluster_rate, paired_difference

PAPER = {
    "success": {"heuristic": None, "initial": 0.325, "passive": 0.525, "active": 0.50},
    "side": {"initial": 0.786, "passive": 1.0, "active": 0.933},
    "overhead": {"initial": 0.077, "passive": 0.345, "active": 0.24},
    "entropy_active": {"config": -6.1, "palm_pose": 0.1, "joints": -6.0},
    "entropy_heuristic": {"config": -33.6, "palm_pose": -1.5, "joints": -32.1},
    "arms": {"max_success": (0.965, 8.11, 933), "max_uncertainty": (0.922, 4.15, 522), "explore": (0.933, 2.53, 597)},
}


METHOD_COLOURS = {"heuristic": "tab:gray", "initial": "tab:blue", "passive": "tab:orange", "active": "tab:red",
                  "control": "tab:purple"}
"""One colour per method in every figure of the report."""


COMPARISONS = (("active", "passive"), ("active", "control"), ("active", "initial"), ("control", "initial"),
               ("passive", "initial"), ("initial", "heuristic"))
"""The paired differences the report judges: active - control is what the queries add; active -
passive is the paper's question."""


ALPHA = 0.05
"""A difference survives when its 95 % interval over objects x seeds excludes 0 and the sign-flip test over
objects gives p < ALPHA (:func:`activegrasp.metrics.paired_difference`)."""


def _outcomes(result: dict, seed) -> dict[tuple, bool]:
    """A result's scene outcomes keyed (seed, object, pose): the key paired_difference pairs on."""
    return {(seed, s["object"], int(s["pose"])): bool(s["success"]) for s in result.get("scenes", [])}


_LOADED: list[Path] = []  # the files this report read, the last one named when its content is wrong


def _load(path: Path, kind: type = dict):
    """A JSON file of the experiment, of top-level type ``kind``; a damaged one is a one-line error."""
    _LOADED.append(path)
    return read_json(path, kind)


def _load_lines(path: Path) -> list[dict]:
    """A JSON-lines log (the bandit's decisions, the updates)."""
    _LOADED.append(path)
    return read_jsonl(path, hint="rerun activegrasp experiment on the folder")


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _num(x, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


class _Report:
    """What the sections share: the folder's layout and records, the markdown and the figures."""

    def __init__(self, out: Path) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self.plt = plt
        self.layout = Layout(out)
        self.exp = _load(self.layout.meta)["config"]
        self.stages = _load(self.layout.stages) if self.layout.stages.is_file() else {}
        self.md: list[str] = []
        self.images: list[tuple[str, str]] = []
        self.pngs: dict[str, bytes] = {}  # written at the end, once every file read was good
        self._results: dict[Path, dict] = {}
        self.data: dict = {"experiment": self.exp, "success": {}, "differences": {}}  # report.json: every number shown

    def result(self, path: Path) -> dict:
        if path not in self._results:
            self._results[path] = _load(path)
        return self._results[path]

    def evals(self) -> dict[str, dict[str, list[tuple[int | None, dict]]]]:
        """test set -> method -> [(seed index, evaluation result)], from the stage records."""
        res: dict[str, dict[str, list]] = {}
        for rec in records(self.stages, "eval"):
            f = self.layout.eval_file(rec["test_set"], rec["method"], rec["seed_index"])
            res.setdefault(rec["test_set"], {}).setdefault(rec["method"], []).append((rec["seed_index"], self.result(f)))
        return res

    def save(self, fig, name: str, caption: str) -> None:
        import io

        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, dpi=100, format="png")
        self.pngs[name] = buf.getvalue()
        self.plt.close(fig)
        self.images.append((name, caption))
        self.md.extend([f"![{caption}](figures/{name})", ""])


def _pooled(runs: list[tuple[int | None, dict]]) -> dict:
    """The object-level rate of one method over its seeds (objects x seeds resampled)."""
    succ, obj, seed = [], [], []
    for k, r in runs:
        for s in r.get("scenes", []):
            succ.append(bool(s["success"]))
            obj.append(s["object"])
            seed.append(-1 if k is None else k)
    return cluster_rate(succ, obj, seed)


def _rate_json(pooled: dict, rates: list) -> dict:
    return {"success_rate": pooled["success_rate"], "ci95_objects": list(pooled["ci95_objects"]), "n": pooled["n"],
            "effective_n": pooled["effective_n"], "design_effect": pooled["design_effect"], "per_seed": [float(x) for x in rates]}


def _difference_json(c: dict) -> dict:
    return {k: (list(c[k]) if k == "ci95" else [float(x) for x in c[k]] if k == "per_seed" else c[k])
            for k in ("difference", "ci95", "per_seed", "wins", "losses", "p_value", "verdict", "n_objects") if k in c}


def _ci(lo_hi) -> str:
    return f"[{100 * lo_hi[0]:.0f}, {100 * lo_hi[1]:.0f}]"


def _comparison(runs_a: list[tuple[int | None, dict]], runs_b: list[tuple[int | None, dict]]) -> dict:
    a, b = {}, {}
    for k, r in runs_a:
        a.update(_outcomes(r, k))
    for k, r in runs_b:
        b.update(_outcomes(r, k))
    return paired_difference(a, b, alpha=ALPHA)


def _seeds_present(rep: _Report) -> int:
    """The learning seeds the folder's evaluations hold (a part or a merge of some of the experiment's)."""
    return len({r["seed_index"] for r in records(rep.stages, "eval") if r.get("seed_index") is not None})
