"""Records that travel (activegrasp.portable): paths relative to the run folder, objects folders by name and content
digest; the experiment's records hold no absolute path; a folder of old records with an absolute objects path is the
same experiment as the reference of its files."""

import json
import shutil

from activegrasp.portable import (
    absolute_paths,
    folder_ref,
    folder_refs,
    identity_ref,
    portable,
    portable_path,
    with_refs,
)


def _meshes(root):
    (root / "a").mkdir(parents=True)
    (root / "a" / "mesh.obj").write_text("v 0 0 0\n")
    (root / "objects.json").write_text("{}")
    return root


def test_an_objects_folder_is_named_by_its_content_wherever_it_lies(tmp_path):
    one, two = _meshes(tmp_path / "x" / "ycb"), tmp_path / "y" / "ycb"
    shutil.copytree(one, two)
    (two / ".DS_Store").write_text("noise")  # hidden files are not content
    assert folder_ref(one) == folder_ref(two) and folder_ref(one).startswith("ycb@sha256:")
    (two / "a" / "mesh.obj").write_text("v 0 0 1\n")
    assert folder_ref(one) != folder_ref(two)
    assert identity_ref(str(one)) == folder_ref(one) and identity_ref(None) is None
    assert identity_ref(folder_ref(one)) == folder_ref(one)  # a reference stays one
    assert with_refs({"objects_dir": str(one), "seeds": 5}) == {"objects_dir": folder_ref(one), "seeds": 5}


def test_paths_become_relative_to_the_run_folder_and_objects_folders_references(tmp_path):
    ycb = _meshes(tmp_path / "shared" / "ycb")
    run = tmp_path / "runs" / "eu_s0"
    refs = folder_refs(ycb)
    rec = {"model_path": str(run / "active_s0" / "final.pt"), "objects_dir": str(ycb), "mesh": str(ycb / "a" / "mesh.obj"),
           "reused_from": str(tmp_path / "runs" / "eu_s1"), "note": "a / b", "n": 3, "rates": [0.5, "/x"]}
    out = portable(rec, run, refs)
    ref = folder_ref(ycb)
    assert out["model_path"] == "active_s0/final.pt" and out["objects_dir"] == ref and out["mesh"] == f"{ref}/a/mesh.obj"
    assert out["reused_from"] == "../eu_s1" and out["note"] == "a / b" and out["n"] == 3 and out["rates"][0] == 0.5
    assert not absolute_paths(out) and absolute_paths(rec)
    assert portable_path(str(run), run) == "."


def test_an_experiments_records_name_no_absolute_path(tiny_experiment):
    out, _, _ = tiny_experiment
    held = {}
    for f in out.rglob("*.json"):
        if f.relative_to(out).parts[0] in ("observations", "encoders"):
            continue
        found = absolute_paths(json.loads(f.read_text()))
        if found:
            held[str(f.relative_to(out))] = found[:2]
    assert not held, held


def test_a_folder_made_with_an_absolute_objects_path_is_the_experiment_of_its_files(tmp_path):
    """Identities made before references named the objects folder by its path: resumed and merged when that path
    holds the files the reference names, refused when it holds others."""
    from activegrasp.experiment.runner import _more_seeds

    ycb = _meshes(tmp_path / "ycb")
    want = {"objects_dir": folder_ref(ycb), "train_objects_dir": None, "seeds": 5, "recipe": "paper"}
    assert _more_seeds({**want, "objects_dir": str(ycb)}, want) == want
    assert _more_seeds({**want, "objects_dir": str(ycb), "seeds": 2}, want) == want  # the seeds may grow too
    (ycb / "a" / "mesh.obj").write_text("v 1 1 1\n")
    assert _more_seeds({**want, "objects_dir": str(ycb)}, want) is None
