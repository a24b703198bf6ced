"""Bad input everywhere: each row is a command a demanding user might type; every one must exit 2 with
exactly one line on stderr, no traceback, within seconds, and leave every file there byte-identical."""

import hashlib
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from activegrasp.collect import CollectConfig, collect


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    good = d / "good.h5"
    collect(CollectConfig(objects=("can_01",), scenes_per_object=1, grasps_per_scene=1, seed=0), good, quiet=True)
    (d / "trunc.h5").write_bytes(good.read_bytes()[:4096])
    (d / "text.pt").write_text("my notes, not a model")
    (d / "fake.h5").write_text("not HDF5 at all")
    (d / "words.txt").write_text("one two three")
    (d / "lonely.metrics.json").write_text('{"mine": 1}')
    for name, edit in (("ver_str.h5", lambda f: f.attrs.__setitem__("format_version", "one")),
                       ("ver_list.h5", lambda f: f.attrs.__setitem__("format_version", [1, 1])),
                       ("ver_float.h5", lambda f: f.attrs.__setitem__("format_version", 1.5)),
                       ("config_bad.h5", lambda f: f.attrs.__setitem__("config", "{not json")),
                       ("commit_big.h5", lambda f: f["commit"].__setitem__(slice(None), np.array([50, 500]))),
                       ("commit_neg.h5", lambda f: f["commit"].__setitem__(slice(None), np.array([-1, 0]))),
                       ("no_grasps.h5", lambda f: f.__delitem__("grasps"))):
        shutil.copy(good, d / name)
        with h5py.File(d / name, "a") as f:
            edit(f)
    # a real (untrained) model and damaged copies of it; clouds, camera poses and manifests
    import pickle

    import torch

    from activegrasp.models.grasp_model import GraspModel, save_model

    m = GraspModel()
    m.set_normalisation(torch.randn(50, 14), torch.rand(5, 3) * 0.2 + 0.05)
    save_model(d / "model.pt", m, {}, [], {})
    blob = torch.load(d / "model.pt", weights_only=True)
    for name, change in (("m_badcfg.pt", {"config": "{broken"}), ("m_ver1str.pt", {"format_version": "1"}),
                         ("m_nan.pt", {"state_dict": {k: torch.full_like(v, float("nan")) if v.is_floating_point() else v
                                                  for k, v in blob["state_dict"].items()}})):
        torch.save({**blob, **change}, d / name)
    rng = np.random.default_rng(0)
    np.save(d / "cloud_complex.npy", rng.random((100, 3)) + 1j)
    np.save(d / "cloud.npy", rng.random((100, 3)))
    (d / "pose.npy").write_bytes(pickle.dumps({"not": "a matrix"}))
    (d / "pose_words.txt").write_text("one two three four")
    for sub, text in (("objs_mass", '{"objects": {"a": {"mass_kg": "heavy"}}}'), ("objs_str", '{"objects": {"a": "x"}}'),
                      ("objs_top", '{"a": {"mass_kg": 0.2}}')):
        (d / sub).mkdir()
        (d / sub / "objects.json").write_text(text)
    (d / "exp_foreign").mkdir()
    (d / "exp_foreign" / "thesis.tex").write_text("precious")
    return d


CASES = [
    ("collect", "--objects", "can_01", "--scenes-per-object", "100000000000000000000", "--out", "{d}/new.h5"),
    ("collect", "--objects", "can_01", "--seed", "-1", "--out", "{d}/new.h5"),
    ("collect", "--objects", "can_01", "--seed", str(2**63), "--out", "{d}/new.h5"),
    ("collect", "--objects", "no_such_object", "--out", "{d}/new.h5"),
    ("collect", "--objects", "can_01", "--out", "{d}/fake.h5"),
    ("collect", "--objects", "can_01", "--out", "{d}/trunc.h5"),
    ("collect", "--objects", "can_01", "--out", "{d}/words.txt/x.h5"),
    ("collect", "--objects", "can_01", "--out", "{d}/config_bad.h5"),
    ("info", "{d}/trunc.h5"),
    ("info", "{d}/missing.h5"),
    ("info", "{d}/ver_str.h5"),
    ("info", "{d}/ver_list.h5"),
    ("info", "{d}/ver_float.h5"),
    ("info", "{d}/config_bad.h5"),
    ("info", "{d}/commit_big.h5"),
    ("info", "{d}/commit_neg.h5"),
    ("info", "{d}/no_grasps.h5"),
    ("train", "--data", "{d}/trunc.h5", "--out", "{d}/m.pt"),
    ("train", "--data", "{d}/good.h5", "--out", "{d}/text.pt"),
    ("train", "--data", "{d}/good.h5", "--out", "{d}/lonely.pt"),
    ("train", "--data", "{d}/good.h5", "--out", "{d}/m.pt", "--lr", "inf"),
    ("train", "--data", "{d}/good.h5", "--out", "{d}/m.pt", "--lr", "nan"),
    ("evaluate", "--planner", "heuristic", "--objects", "mug", "--out", "{d}/good.h5"),
    ("evaluate", "--planner", "heuristic", "--objects", "mug", "--out", "{d}/text.pt"),
    ("evaluate", "--planner", "heuristic", "--objects", "mug", "--poses-per-object", "1e20"),
    ("evaluate", "--model", "{d}/text.pt", "--objects", "mug"),
    ("evaluate", "--model", "{d}/missing.pt", "--objects", "mug", "--prior-weight", "nan"),
    ("plan", "--model", "{d}/text.pt", "--object", "mug"),
    ("active", "--model", "{d}/text.pt", "--data", "{d}/good.h5", "--out", "{d}/run"),
    ("active", "--model", "{d}/text.pt", "--data", "{d}/good.h5", "--out", "{d}/run", "--rounds", "1e20"),
    ("entropy", "--data", "{d}/trunc.h5"),
    ("experiment", "--scale", "tiny", "--out", "{d}/exp_foreign"),
    ("experiment", "--scale", "tiny", "--out", "{d}/words.txt"),
    ("experiment", "--scale", "huge", "--out", "{d}/e"),
    ("report", "{d}/exp_foreign"),
    ("render", "--object", "no_such_object", "--out", "{d}/pics"),
    ("plan", "--model", "{d}/m_badcfg.pt", "--object", "mug"),
    ("plan", "--model", "{d}/m_ver1str.pt", "--object", "mug"),
    ("plan", "--model", "{d}/m_nan.pt", "--object", "mug"),
    ("plan", "--model", "{d}/model.pt", "--cloud", "{d}/cloud_complex.npy"),
    ("plan", "--model", "{d}/model.pt", "--cloud", "{d}/cloud.npy", "--camera-pose", "{d}/pose.npy"),
    ("plan", "--model", "{d}/model.pt", "--cloud", "{d}/cloud.npy", "--camera-pose", "{d}/pose_words.txt"),
    ("plan", "--model", "{d}/model.pt", "--object", "mug", "--prior-weight", "inf"),
    ("objects", "--objects-dir", "{d}/objs_mass"),
    ("objects", "--objects-dir", "{d}/objs_str"),
    ("objects", "--objects-dir", "{d}/objs_top"),
    ("objects", "--objects-dir", "{d}/objs_mass", "--cache-dir", "{d}/words.txt"),
]


def _digests(d):
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in d.rglob("*") if p.is_file()}


@pytest.mark.parametrize("case", CASES, ids=[" ".join(c[:2]) + f" #{i}" for i, c in enumerate(CASES)])
def test_bad_input_exits_2_in_one_line_and_touches_nothing(files, case):
    before = _digests(files)
    args = [a.replace("{d}", str(files)) for a in case]
    p = subprocess.run([sys.executable, "-m", "activegrasp", *args], capture_output=True, text=True, timeout=60)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, (args, p.returncode, p.stderr[-2000:])
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert _digests(files) == before, "a pre-existing file changed"
    assert not any(files.rglob("*.tmp")), "a temporary file was left"
