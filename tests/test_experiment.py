"""The experiment end to end at ``tiny`` scale: every stage, the report complete, more seeds added later
(killed and resumed: ``test_crash_safety``)."""

import json
import shutil

from conftest import last_json
from conftest import run_cli as run


def test_the_experiment_finishes_every_stage(tiny_experiment):
    out, r, _ = tiny_experiment
    stages = r["stages"]
    for name in ("heuristic_set_00", "heuristic_set_03", "initial_s0", "passive_s0", "active_s0", "eval_builtin_heuristic",
                 "eval_builtin_initial_s0", "eval_builtin_passive_s0", "eval_builtin_active_s0", "ablation_round-robin",
                 "entropy"):
        assert name in stages, name
    assert json.loads((out / "experiment.json").read_text())["config"]["scale"] == "tiny"


def test_the_report_has_every_section_with_numbers(tiny_experiment):
    out, r, _ = tiny_experiment
    md = (out / "report.md").read_text()
    for section in ("## Success on the test objects (builtin)", "### Which differences survive (builtin, 1 learning seed(s))",
                    "## Diversity", "## Bandit ablations", "| round-robin |", "## Bandit statistics", "## Stages"):
        assert section in md, section
    for method in ("| heuristic |", "| initial |", "| passive |", "| active |"):
        assert method in md
    html = (out / "report.html").read_text()
    assert html.startswith("<!DOCTYPE html>") and "<table>" in html and "http" not in html  # offline
    assert "<h3>Which differences survive" in html and "###" not in html  # every heading level rendered
    for name in r["report"]["figures"]:
        assert (out / "figures" / name).stat().st_size > 2000
        assert f'src="figures/{name}"' in html


def test_a_finished_experiment_is_not_redone_and_other_settings_are_refused(tiny_experiment, tmp_path):
    out, r, _ = tiny_experiment
    work = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.suffix in (".h5", ".pt", ".json")
            and p.parent.name != "figures"}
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


def test_more_seeds_add_their_stages_to_a_finished_experiment(tiny_experiment, tmp_path):
    """On a copy of the finished experiment: a second learning seed is added."""
    src, r, _ = tiny_experiment
    out = tmp_path / "tiny"
    shutil.copytree(src, out)
    again = last_json(run("experiment", "--scale", "tiny", "--seeds", "2", "--out", str(out), "--quiet", "--json"))
    stages = again["stages"]
    for name, rec in r["stages"].items():
        if name != "entropy":  # the entropy table is redone to cover the new seed's queries
            assert stages[name] == rec, name
    for name in ("initial_s1", "passive_s1", "active_s1", "eval_builtin_initial_s1", "eval_builtin_active_s1"):
        assert name in stages, name
    assert stages["entropy"]["runs"] == ["ablation_round-robin", "active_s0", "active_s1"]
    assert json.loads((out / "experiment.json").read_text())["config"]["seeds"] == 2
    md = (out / "report.md").read_text()
    assert "### Which differences survive (builtin, 2 learning seed(s))" in md
    row = next(line for line in md.splitlines() if line.startswith("| active − passive |"))
    assert len(row.split("|")[2].split(",")) == 2  # one difference per seed
    assert row.split("|")[-2].strip().startswith(("survives", "does not survive"))
    fewer = last_json(run("experiment", "--scale", "tiny", "--out", str(out), "--quiet", "--json"))
    assert fewer["stages"] == stages  # a smaller --seeds keeps the experiment's seeds and redoes nothing
