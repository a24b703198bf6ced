"""Write the packaged headline of a checked-in paper-scale run (``src/activegrasp/experiment/paper_headline.json``)
from its ``report.json``: the pooled success of every method and the pooled paired differences, with where they
came from. The small-scale report (``make demo``) shows it beside its own numbers, which cannot reproduce it.

    python benchmarks/paper_headline.py benchmarks/results/experiment_paper_teach [more folders ...]
"""
import json
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "src" / "activegrasp" / "experiment" / "paper_headline.json"


def headline(folder: Path) -> dict:
    rep = json.loads((folder / "report.json").read_text())
    exp = rep["experiment"]
    meta = json.loads((folder / "experiment.json").read_text())
    keep = ("difference", "ci95", "p_value", "verdict", "n_objects")
    parts = [p["part"] for p in meta.get("parts", []) if p.get("part")] or [exp.get("part") or "whole"]
    return {"folder": folder.resolve().relative_to(OUT.parents[3]).as_posix(), "recipe": exp.get("recipe"),
            "parts": parts, "seeds": sum(p.startswith("seed-") for p in parts),
            "provenance": [json.loads(x) for x in sorted({json.dumps(p["provenance"], sort_keys=True) for p in meta.get("parts", [])})]
            or [meta.get("provenance")],
            "success": {m: {"success_rate": v["success_rate"], "ci95_objects": v["ci95_objects"]}
                        for m, v in rep["success"]["pooled"].items()},
            "differences": {k: {f: v[f] for f in keep if f in v} for k, v in rep["differences"]["pooled"].items()}}


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit("usage: paper_headline.py FOLDER [FOLDER ...]")
    runs = [headline(Path(a)) for a in sys.argv[1:]]
    OUT.write_text(json.dumps({"runs": runs}, indent=1) + "\n")
    print(OUT)
