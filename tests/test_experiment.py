"""The experiment end to end at ``tiny`` scale: every stage, the report complete, more seeds added later
(killed and resumed: ``test_crash_safety``)."""

import json
import re
import shutil

import pytest

from conftest import last_json
from conftest import run_cli as run


def test_the_experiment_finishes_every_stage(tiny_experiment):
    out, r, _ = tiny_experiment
    stages = r["stages"]
    for name in ("heuristic_set_00", "heuristic_set_03", "initial_s0", "passive_s0", "active_s0", "control_s0",
                 "eval_builtin_heuristic", "eval_builtin_initial_s0", "eval_builtin_passive_s0", "eval_builtin_active_s0",
                 "eval_builtin_control_s0", "eval_novel_heuristic", "eval_novel_active_s0", "eval_novel_control_s0",
                 "label_active_s0_n6", "label_passive_s0_n18", "ablation_round-robin", "entropy"):
        assert name in stages, name
    evals = [v for v in stages.values() if v.get("kind") == "eval"]
    assert {(v["test_set"], v["method"]) for v in evals} == {(s, m) for s in ("builtin", "novel")
                                                              for m in ("heuristic", "initial", "passive", "active", "control")}
    meta = json.loads((out / "experiment.json").read_text())
    assert meta["format_version"] == 5 and set(meta["provenance"]) == {"package_version", "git_commit", "git_dirty", "src_tree"}
    assert json.loads((out / "experiment.json").read_text())["config"]["scale"] == "tiny"


def test_the_report_has_every_section_with_numbers(tiny_experiment):
    out, r, _ = tiny_experiment
    md = (out / "report.md").read_text()
    for section in ("## Success on the test objects (builtin, 2 objects)", "## Success on the test objects (novel, 2 objects)",
                    "### Which differences survive (builtin, 1 learning seed(s))", "| active − control |", "**Statistics.**",
                    "## Diversity", "## Bandit ablations", "| round-robin |", "## Arm statistics, active_s0 (paper Table I's columns)", "## Stages",
                    "The queries' strategy is `uncertainty+success`, not the bandit"):  # the default recipe's mixture
        assert section in md, section
    for method in ("| heuristic |", "| initial |", "| passive |", "| active |", "| control |"):
        assert method in md
    html = (out / "report.html").read_text()
    assert html.startswith("<!DOCTYPE html>") and "<table>" in html and "http" not in html  # offline
    assert "<h3>Which differences survive" in html and "###" not in html  # every heading level rendered
    for name in r["report"]["figures"]:
        assert (out / "figures" / name).stat().st_size > 2000
        assert f'src="figures/{name}"' in html
    text = re.sub(r"<[^>]+>", "", html)  # what a reader sees: no markdown left unrendered
    for literal in ("**", "|---", "![", "> **"):
        assert literal not in text, literal
    assert "<strong>Statistics.</strong>" in html and "<blockquote>" in html
    assert "This run is at the `tiny` scale" in md  # beside it, the checked-in paper-scale headline
    box = md[md.index("> **What this run shows**"):md.index("## Success on the test objects")]
    assert "survive:" in box and md.index("> **What this run shows**") < md.index("## Success")
    pooled = json.loads((out / "report.json").read_text())["differences"]["pooled"]
    for name, c in pooled.items():  # the box says each pooled difference, on the side its verdict puts it
        side = box.index("Differences that do not survive")
        where = box.index(f"{name.replace(' - ', ' − ')}: {100 * c['difference']:+.1f} points")
        assert (where < side) == (c["verdict"] == "survives"), name


def test_one_colour_per_method_in_every_figure(tiny_experiment):
    """The success, calibration and label-efficiency figures draw each method in its colour of METHOD_COLOURS."""
    from matplotlib.colors import to_hex

    from activegrasp.experiment import report

    seen = {}
    real_save = report._Report.save

    def save(self, fig, name, caption):
        for ax in fig.axes:
            handles, labels = ax.get_legend_handles_labels()
            for h, label in zip(handles, labels, strict=True):
                m = label.split(" ")[0]
                if m in report.METHOD_COLOURS:
                    colour = h.patches[0].get_facecolor() if hasattr(h, "patches") else (
                        h.lines[0].get_color() if hasattr(h, "lines") else h.get_color())
                    seen.setdefault(m, set()).add(to_hex(colour))
        real_save(self, fig, name, caption)

    import pytest

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(report._Report, "save", save)
        report.write_report(tiny_experiment[0])
    assert set(seen) >= {"heuristic", "initial", "passive", "active", "control"}
    for m, colours in seen.items():
        assert colours == {to_hex(report.METHOD_COLOURS[m])}, m


def test_a_finished_experiment_is_not_redone_and_other_settings_are_refused(tiny_experiment, tmp_path):
    out, r, _ = tiny_experiment
    work = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.suffix in (".h5", ".pt", ".json")
            and p.parent.name != "figures" and p.name != "report.json"}  # the report is written anew, like report.md
    again = last_json(run("experiment", "--scale", "tiny", "--out", str(out), "--quiet", "--json"))
    assert again["stages"] == r["stages"]
    assert {p: p.stat().st_mtime_ns for p in work} == work  # no dataset, model or result was written again
    p = run("experiment", "--scale", "tiny", "--seed", "1", "--out", str(out), check=False)
    assert p.returncode == 2 and "other settings" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    p = run("experiment", "--scale", "tiny", "--out", str(mine), check=False)
    assert p.returncode == 2 and "did not write" in p.stderr and (mine / "thesis.tex").read_text() == "precious"


@pytest.mark.slow  # 30 s, to keep the default run under 10 minutes; seed parts (test_parts.py) add seeds by default
def test_more_seeds_add_their_stages_to_a_finished_experiment(tiny_experiment, tmp_path):
    """On a copy of the finished experiment: a second learning seed is added."""
    src, r, _ = tiny_experiment
    out = tmp_path / "tiny"
    shutil.copytree(src, out)
    again = last_json(run("experiment", "--scale", "tiny", "--seeds", "2", "--out", str(out), "--quiet", "--json"))
    stages = again["stages"]
    for name, rec in r["stages"].items():
        if name not in ("entropy", "finished"):  # the entropy table is redone to cover the new seed's queries
            assert stages[name] == rec, name
    assert set(stages["finished"]["stages"]) == set(stages) - {"finished", "machines"}
    for name in ("initial_s1", "passive_s1", "active_s1", "control_s1", "eval_builtin_initial_s1", "eval_builtin_active_s1",
                 "eval_novel_control_s1", "label_active_s1_n6", "label_passive_s1_n18", "variance_encoder_v1",
                 "variance_heads_v1", "variance_planner_v1", "variance_scenes_v1"):
        assert name in stages, name
    assert stages["entropy"]["runs"] == ["ablation_round-robin", "active_s0", "active_s1"]
    assert json.loads((out / "experiment.json").read_text())["config"]["seeds"] == 2
    md = (out / "report.md").read_text()
    assert "### Which differences survive (builtin, 2 learning seed(s))" in md
    assert "## Where the seed spread comes from (novel test set, passive model)" in md
    assert "the learning seeds share one frozen encoder" in md  # --encoders shared, the default
    for source in ("| all (learning seed) |", "| encoder |", "| heads |", "| planner |", "| scenes |"):
        row = next(line for line in md.splitlines() if line.startswith(source))
        assert len(row.split("|")[2].split(",")) == 2, row  # two variants each
    row = next(line for line in md.splitlines() if line.startswith("| active − passive |"))
    assert len(row.split("|")[2].split(",")) == 2  # one difference per seed
    assert row.split("|")[-2].strip().startswith(("survives", "does not survive"))
    fewer = last_json(run("experiment", "--scale", "tiny", "--out", str(out), "--quiet", "--json"))
    assert fewer["stages"] == stages  # a smaller --seeds keeps the experiment's seeds and redoes nothing


def _success_rows(md: str, set_name: str) -> dict[str, list[str]]:
    """The success table of one test set: method -> its cells."""
    lines = md.splitlines()
    i = next(j for j, line in enumerate(lines) if line.startswith(f"## Success on the test objects ({set_name},"))
    rows = {}
    for line in lines[i + 4:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = cells
    return rows


def test_the_reports_numbers_are_the_evaluations(tiny_experiment):
    out, _, _ = tiny_experiment
    md = (out / "report.md").read_text()
    for set_name in ("builtin", "novel"):
        rows = _success_rows(md, set_name)
        for method in ("heuristic", "initial", "passive", "active", "control"):
            name = method if method == "heuristic" else f"{method}_s0"
            r = json.loads((out / "eval" / set_name / f"{name}.json").read_text())
            scenes = r["scenes"]
            k, n = sum(s["success"] for s in scenes), len(scenes)
            cells = rows[method]
            assert cells[1].startswith(f"{100 * k / n:.1f} %"), (set_name, method, cells)
            assert cells[2] == f"{100 * r['overall']['success_rate']:.1f}"
            assert cells[4].startswith(f"{n} (")


def test_report_json_holds_the_numbers_the_markdown_shows(tiny_experiment):
    """report.json beside report.md: every success rate, interval and paired difference of the tables, per
    test set and pooled over all of them, and the stage times."""
    out, _, _ = tiny_experiment
    md = (out / "report.md").read_text()
    rep = json.loads((out / "report.json").read_text())
    assert set(rep["success"]) == {"builtin", "novel", "pooled"} and set(rep["differences"]) == {"builtin", "novel", "pooled"}
    for set_name in ("builtin", "novel"):
        rows = _success_rows(md, set_name)
        for method, cells in rows.items():
            j = rep["success"][set_name][method]
            lo, hi = j["ci95_objects"]
            assert cells[1] == f"{100 * j['success_rate']:.1f} % [{100 * lo:.0f}, {100 * hi:.0f}]", (set_name, method)
            assert cells[4].startswith(f"{j['n']} (")
    lines = md.splitlines()
    start = next(i for i, x in enumerate(lines) if x.startswith("## Pooled over every test set"))
    pooled_rows = {}
    for line in lines[start + 4:]:  # (the heading, a blank line, the header and its rule)
        if not line.startswith("| "):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        pooled_rows[cells[0]] = cells
    assert set(pooled_rows) == set(rep["success"]["pooled"]) and "active" in pooled_rows
    for method, cells in pooled_rows.items():  # the headline table is report.json's pooled rates
        j = rep["success"]["pooled"][method]
        lo, hi = j["ci95_objects"]
        assert cells[1] == f"{100 * j['success_rate']:.1f} % [{100 * lo:.0f}, {100 * hi:.0f}]", method
        assert cells[2] == ", ".join(f"{100 * x:.1f}" for x in j["per_seed"]) and cells[4].startswith(f"{j['n']} (")
    tables = {}  # "### Which differences survive (set, ...)" and the pooled table: comparison -> cells
    current = None
    for line in md.splitlines():
        if line.startswith("### Which differences survive ("):
            current = line.split("(")[1].split(",")[0]
        elif line.startswith("| comparison (pooled)"):
            current = "pooled"
        elif line.startswith("#"):
            current = None
        elif line.startswith("| ") and " − " in line.split("|")[1] and current:
            cells = [c.strip() for c in line.strip("|").split("|")]
            tables.setdefault(current, {})[cells[0].replace(" − ", " - ")] = cells
    assert set(tables) == {"builtin", "novel", "pooled"}
    for set_name, rows in tables.items():
        assert set(rows) == set(rep["differences"][set_name]), set_name
        for comp, cells in rows.items():
            d = rep["differences"][set_name][comp]
            mean = cells[1] if set_name == "pooled" else cells[2]
            assert mean.startswith(f"{100 * d['difference']:+.1f}"), (set_name, comp, cells)
            if d["ci95"][0] is not None:  # the interval of the table is the JSON's
                assert mean.endswith(f"[{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}]"), (set_name, comp, cells)
            assert cells[-1] == d["verdict"] and cells[-2] == f"{d['p_value']:.3g}"
            assert f"{d['wins']} / {d['losses']}" in cells
    st = rep["stage_times"]
    assert st["total_s"] >= st["core_s"] > 0 and set(st["stages"]) == set(json.loads((out / "stages.json").read_text())) - {"finished", "machines"}


def test_a_stage_renamed_in_the_layout_cannot_break_the_report(tiny_experiment, tmp_path, monkeypatch):
    """The report reads the stages' records and the layout's paths, never file or key names: renaming every
    stage key, and moving the evaluations to where a changed layout puts them, gives the same report."""
    from activegrasp.experiment import layout as layout_module
    from activegrasp.experiment.report import write_report

    src, _, _ = tiny_experiment
    out = tmp_path / "renamed"
    shutil.copytree(src, out, ignore=shutil.ignore_patterns("report.*"))
    stages = json.loads((out / "stages.json").read_text())
    (out / "stages.json").write_text(json.dumps({f"renamed_{i}_{k[::-1]}": v for i, (k, v) in enumerate(stages.items())}))
    original = layout_module.Layout.eval_file
    monkeypatch.setattr(layout_module.Layout, "eval_file",
                        lambda self, s, m, k: self.root / "moved" / f"{m}-{s}-{'x' if k is None else k}.json")
    for rec in stages.values():
        if rec.get("kind") == "eval":
            new = out / "moved" / f"{rec['method']}-{rec['test_set']}-{'x' if rec['seed_index'] is None else rec['seed_index']}.json"
            new.parent.mkdir(exist_ok=True)
            original(layout_module.Layout(out), rec["test_set"], rec["method"], rec["seed_index"]).rename(new)
    write_report(out)

    def body(md: str) -> str:
        return md.split("## Stages")[0]

    assert body((out / "report.md").read_text()) == body((src / "report.md").read_text())


def test_the_packaged_paper_headline_is_the_checked_in_runs():
    """src/activegrasp/experiment/paper_headline.json (which the small-scale report shows) says what the checked-in
    paper-scale runs' report.json say, pooled over every test set."""
    from pathlib import Path

    from activegrasp.experiment.report import PAPER_HEADLINE

    root = Path(__file__).resolve().parents[1]
    runs = json.loads(PAPER_HEADLINE.read_text())["runs"]
    assert runs
    for r in runs:
        rep = json.loads((root / r["folder"] / "report.json").read_text())
        assert rep["experiment"]["scale"] == "paper" and rep["experiment"]["recipe"] == r["recipe"]
        for m, v in r["success"].items():
            assert v["success_rate"] == rep["success"]["pooled"][m]["success_rate"], (r["folder"], m)
        for k, v in r["differences"].items():
            assert v["difference"] == rep["differences"]["pooled"][k]["difference"] and v["verdict"] == rep["differences"]["pooled"][k]["verdict"]


def test_the_summary_box_files_each_difference_by_its_verdict():
    """The box at the top lists under "survive" exactly the differences whose verdict is survives (a fake report's
    data: the tiny experiment's differences rarely survive)."""
    from types import SimpleNamespace

    from activegrasp.experiment.report import _summary_box

    diffs = {"active - passive": {"difference": 0.081, "ci95": [0.02, 0.14], "p_value": 0.004, "verdict": "survives"},
             "active - control": {"difference": -0.012, "ci95": [-0.05, 0.03], "p_value": 0.61,
                                  "verdict": "does not survive (not separated from 0)"}}
    rep = SimpleNamespace(data={"differences": {"pooled": diffs}}, exp={"seeds": 2},
                          stages={"e": {"kind": "eval", "seed_index": 0}, "f": {"kind": "eval", "seed_index": 1}})
    box = "\n".join(_summary_box(rep))
    survive = next(x for x in box.splitlines() if x.startswith("> Differences that survive"))
    not_survive = next(x for x in box.splitlines() if x.startswith("> Differences that do not survive"))
    assert "active − passive: +8.1 points [+2.0, +14.0], p = 0.004" in survive and "control" not in survive
    assert "active − control: -1.2 points" in not_survive and "passive" not in not_survive
    assert "pooled over every test set, 2 learning seed(s) of the experiment's 2" in box


def test_a_recipe_whose_final_fit_is_fresh_fits_its_label_efficiency_points(finished_tiny_experiment, tmp_path, monkeypatch):
    """With ``final_fit`` fresh the active points of the label-efficiency curve are fresh fits of the initial data plus
    the run's first n queries (fitted as the passive models are, on the initial model's encoder), not round checkpoints."""
    import dataclasses

    import torch

    from activegrasp.active import recipes
    from activegrasp.experiment.config import ExperimentConfig
    from activegrasp.experiment.runner import _Experiment
    from activegrasp.models import load_model
    from activegrasp.models.grasp_model import model_encoder_digest
    from activegrasp.runtime import Runtime

    folder = tmp_path / "tiny"
    shutil.copytree(finished_tiny_experiment, folder)
    stages = json.loads((folder / "stages.json").read_text())
    active_points = [k for k in stages if k.startswith("label_") and "active_s0_n" in k]
    assert active_points
    (folder / "stages.json").write_text(json.dumps({k: v for k, v in stages.items() if k not in active_points}))
    monkeypatch.setitem(recipes.RECIPES, recipes.DEFAULT, dataclasses.replace(recipes.RECIPES[recipes.DEFAULT], final_fit="fresh"))
    rt = Runtime(quiet=True).resolved()
    exp = _Experiment(ExperimentConfig(scale="tiny"), folder, rt)
    with rt.session():
        exp.sets = exp.heuristic_data()  # as run() does (finished: nothing collected)
        exp.initial_sets = [str(p) for p in exp.sets[: exp.sz.initial_sets]]
        exp.label_efficiency(0)
    done = json.loads((folder / "stages.json").read_text())
    assert all(k in done for k in active_points)
    L, M = exp.layout, exp.sz.queries_per_round
    initial, _ = load_model(L.model("initial", 0))
    for r in exp.quarters():
        n = r * M
        model, info = load_model(L.label_model(0, n, "active"))
        assert [d["path"] for d in info["datasets"]] == [*exp.initial_sets, str(L.label_queries(0, n))]
        assert info["datasets"][-1]["n_grasps"] == n
        assert model_encoder_digest(model) == model_encoder_digest(initial)
        ckpt, _ = load_model(L.run_dir("active", 0) / "checkpoints" / f"round_{r:04d}.pt")
        assert not torch.equal(model.state_dict()["classifier.obj1.weight"], ckpt.state_dict()["classifier.obj1.weight"])
        assert L.label_file("active", 0, n).is_file()


def test_the_report_opens_with_the_short_answers_of_its_records(tiny_experiment):
    """Under its title the report gives the short answers report.json's numbers give (the sentences docs/results.md
    quotes for the checked-in runs)."""
    from activegrasp.experiment.report.answers import short_answers

    out, _, _ = tiny_experiment
    lines = (out / "report.md").read_text().splitlines()
    data = json.loads((out / "report.json").read_text())
    found = short_answers(data)
    assert lines[2] == "## Short answers" and len(found) >= 4
    for _, question, answer in found:
        assert f"- **{question}** {answer}" in lines
    assert {"per_object", "failures", "calibration"} <= set(data)
    f = data["failures"]["pooled"]["active"]
    assert f["n"] == f["successes"] + sum(f["reasons"].values())


def test_the_report_shows_success_under_the_fields_other_tests(tiny_experiment):
    """Every evaluation's trials carry the six-direction and shake labels; the report pools them per method, never
    above our lift test's rate, and its numbers are the scenes' counts."""
    out, _, _ = tiny_experiment
    rep = json.loads((out / "report.json").read_text())
    assert "## Success under the field's other tests" in (out / "report.md").read_text()
    assert set(rep["hold_tests"]) == {"heuristic", "initial", "passive", "active", "control"}
    for method, row in rep["hold_tests"].items():
        name = method if method == "heuristic" else f"{method}_s0"
        scenes = [s for set_name in ("builtin", "novel")
                  for s in json.loads((out / "eval" / set_name / f"{name}.json").read_text())["scenes"]]
        assert row["success"]["n"] == len(scenes) > 0, method
        for t in ("success", "six_direction", "shake"):
            assert row[t]["success_rate"] == pytest.approx(sum(bool(s[t]) for s in scenes) / len(scenes)), (method, t)
            assert row[t]["success_rate"] <= row["success"]["success_rate"]
