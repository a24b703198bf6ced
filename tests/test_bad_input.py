"""Bad input everywhere: each row is a command a demanding user might type (every command, every option:
missing, wrong type, NaN/inf, negative, zero, huge, unknown names, bad paths, damaged and hostile files).
Every one must exit 2 with exactly one line on stderr naming the problem, no traceback, within seconds,
and leave every file there byte-identical, with nothing new written. The default run takes the first
case of each (command, option) group; ``make test-all`` runs the whole table."""

from __future__ import annotations

import hashlib
import os
import pickle
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from activegrasp.collect import CollectConfig, collect
from conftest import cli_in_process

PWNED = "PWNED"  # a hostile pickle would create this file beside the fixtures


class _Hostile:
    def __reduce__(self):
        return (os.system, (f"touch {PWNED}",))


def _damaged_datasets(d: Path, good: Path) -> None:
    (d / "trunc.h5").write_bytes(good.read_bytes()[:4096])
    (d / "empty.h5").write_bytes(b"")
    (d / "fake.h5").write_text("not HDF5 at all")
    (d / "pickle.h5").write_bytes(pickle.dumps(_Hostile()))
    with h5py.File(d / "other.h5", "w") as f:  # HDF5, but someone else's
        f["x"] = np.arange(10)
    flipped = bytearray(good.read_bytes())
    for i in range(2048, len(flipped), 997):
        flipped[i] ^= 0xFF
    (d / "flipped.h5").write_bytes(bytes(flipped))
    for name, edit in (("ver_str.h5", lambda f: f.attrs.__setitem__("format_version", "one")),
                       ("ver_list.h5", lambda f: f.attrs.__setitem__("format_version", [1, 1])),
                       ("ver_float.h5", lambda f: f.attrs.__setitem__("format_version", 1.5)),
                       ("ver_future.h5", lambda f: f.attrs.__setitem__("format_version", 99)),
                       ("config_bad.h5", lambda f: f.attrs.__setitem__("config", "{not json")),
                       ("config_list.h5", lambda f: f.attrs.__setitem__("config", "[1, 2]")),
                       ("commit_big.h5", lambda f: f["commit"].__setitem__(slice(None), np.array([50, 500]))),
                       ("commit_neg.h5", lambda f: f["commit"].__setitem__(slice(None), np.array([-1, 0]))),
                       ("no_commit.h5", lambda f: f.__delitem__("commit")),
                       ("no_grasps.h5", lambda f: f.__delitem__("grasps")),
                       ("no_format.h5", lambda f: f.attrs.__delitem__("format"))):
        shutil.copy(good, d / name)
        with h5py.File(d / name, "a") as f:
            edit(f)


def _damaged_models(d: Path) -> None:
    import torch

    from activegrasp.models.grasp_model import GraspModel, save_model

    m = GraspModel()
    m.set_normalisation(torch.randn(50, 14), torch.rand(5, 3) * 0.2 + 0.05)
    save_model(d / "model.pt", m, {}, [], {})
    blob = torch.load(d / "model.pt", weights_only=True)
    nan = {k: torch.full_like(v, float("nan")) if v.is_floating_point() else v for k, v in blob["state_dict"].items()}
    for name, change in (("m_badcfg.pt", {"config": "{broken"}), ("m_ver1str.pt", {"format_version": "1"}),
                         ("m_nan.pt", {"state_dict": nan}), ("m_future.pt", {"format_version": 99}),
                         ("m_nostate.pt", {"state_dict": {}}), ("m_kind.pt", {"kind": "wizard"}),
                         ("m_members.pt", {"n_members": 3})):
        torch.save({**blob, **change}, d / name)
    torch.save({"weights": torch.zeros(3)}, d / "m_foreign.pt")
    torch.save(torch.zeros(3), d / "m_tensor.pt")
    torch.save({"x": _Hostile()}, d / "m_hostile.pt")  # code in a pickle: must never run
    (d / "m_rawpickle.pt").write_bytes(pickle.dumps(_Hostile()))
    (d / "m_trunc.pt").write_bytes((d / "model.pt").read_bytes()[:20000])
    (d / "m_empty.pt").write_bytes(b"")
    (d / "text.pt").write_text("my notes, not a model")


def _clouds_and_poses(d: Path) -> None:
    rng = np.random.default_rng(0)
    np.save(d / "cloud.npy", rng.random((100, 3)))
    np.save(d / "cloud_complex.npy", rng.random((100, 3)) + 1j)
    np.save(d / "cloud_2d.npy", rng.random((100, 2)))
    np.save(d / "cloud_empty.npy", np.zeros((0, 3)))
    np.save(d / "cloud_nan.npy", np.full((100, 3), np.nan))
    np.save(d / "cloud_str.npy", np.array([["a", "b", "c"]] * 10))
    np.save(d / "cloud_object.npy", np.array([_Hostile()], dtype=object), allow_pickle=True)
    np.save(d / "cloud_one.npy", np.zeros((1, 3)))
    (d / "cloud_text.ply").write_text("ply\nformat nonsense\n")
    (d / "cloud_text.pcd").write_text("VERSION .7\nFIELDS x y\nDATA ascii\n1 2\n")
    (d / "cloud.xyz").write_text("1 2 3\n")
    np.save(d / "pose_3x3.npy", np.eye(3))
    np.save(d / "pose_scaled.npy", np.diag([2.0, 2.0, 2.0, 1.0]))
    np.save(d / "pose_nan.npy", np.full((4, 4), np.nan))
    (d / "pose.npy").write_bytes(pickle.dumps({"not": "a matrix"}))
    (d / "pose_words.txt").write_text("one two three four")
    (d / "pose_empty.txt").write_text("")


def _object_dirs(d: Path, good_mesh: Path | None) -> None:
    def folder(name: str, files: dict[str, str | bytes]) -> None:
        (d / name).mkdir()
        for fn, text in files.items():
            (d / name / fn).write_bytes(text if isinstance(text, bytes) else text.encode())

    tri = "v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    folder("objs_mass", {"objects.json": '{"objects": {"a": {"mass_kg": "heavy"}}}', "a.obj": tri})
    folder("objs_negmass", {"objects.json": '{"objects": {"a": {"mass_kg": -1}}}', "a.obj": tri})
    folder("objs_str", {"objects.json": '{"objects": {"a": "x"}}', "a.obj": tri})
    folder("objs_top", {"objects.json": '{"a": {"mass_kg": 0.2}}', "a.obj": tri})
    folder("objs_json", {"objects.json": "{not json", "a.obj": tri})
    folder("objs_list", {"objects.json": "[1, 2]", "a.obj": tri})
    folder("objs_missing_mesh", {"objects.json": '{"objects": {"a": {"mesh": "nope.obj"}}}'})
    folder("objs_empty", {})
    folder("objs_garbage", {"a.obj": b"\x00\x01garbage\xff" * 50})
    folder("objs_nofaces", {"a.obj": "v 0 0 0\nv 1 0 0\n"})
    folder("objs_nanmesh", {"a.obj": tri.replace("0.05 0 0", "nan 0 0")})
    folder("objs_mm", {"a.obj": tri.replace("0.05", "50")})
    folder("objs_tiny", {"a.obj": tri.replace("0.05", "0.0001")})
    folder("objs_stl", {"a.stl": b"solid x\nfacet nonsense\n"})
    folder("objs_urdf", {"a.urdf": '<robot><link><inertial><mass value="-3"/></inertial></link></robot>', "a.obj": tri})
    (d / "objs_sub").mkdir()
    folder("objs_sub/a", {"textured.obj": b"\xff\xfe" * 100})


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    good = d / "good.h5"
    collect(CollectConfig(objects=("can_01",), scenes_per_object=1, grasps_per_scene=1, seed=0), good, quiet=True)
    _damaged_datasets(d, good)
    _damaged_models(d)
    _clouds_and_poses(d)
    _object_dirs(d, None)
    (d / "words.txt").write_text("one two three")
    (d / "lonely.metrics.json").write_text('{"mine": 1}')
    (d / "picture.png").write_text("someone's picture")
    (d / "somedir").mkdir()
    (d / "somedir" / "keep.txt").write_text("keep")
    # an active run folder of another run and damaged ones; an experiment folder and damaged ones
    (d / "run_foreign").mkdir()
    (d / "run_foreign" / "thesis.tex").write_text("precious")
    for name, text in (("run_badjson", "{broken"), ("run_otherformat", '{"format": "x"}'),
                       ("run_version", '{"format": "activegrasp.active_run", "format_version": 7}')):
        (d / name).mkdir()
        (d / name / "run.json").write_text(text)
    return d


@pytest.fixture(scope="module")
def exp_files(files, finished_tiny_experiment):
    """``files`` with an experiment folder and damaged ones (the cases that need them share the one
    tiny experiment, so they run on its pytest-xdist worker; the rest of the table runs anywhere)."""
    d = files
    if (d / "exp_ok").exists():
        return d
    exp = d / "exp_ok"
    shutil.copytree(finished_tiny_experiment, exp, ignore=shutil.ignore_patterns("*.h5", "*.pt", "*.png", "report.*"))
    for name, rel, text in (("exp_badstages", "stages.json", "{broken"), ("exp_badconfig", "experiment.json", "[]"),
                            ("exp_badjson", "experiment.json", "{broken"), ("exp_stagelist", "stages.json", "[1]"),
                            ("exp_badeval", "eval/builtin/heuristic.json", "{broken"),
                            ("exp_evalshape", "eval/builtin/heuristic.json", '{"overall": 3}'),
                            ("exp_badentropy", "entropy.json", "{broken"),
                            ("exp_badarms", "active_s0/arms.json", "{broken"),
                            ("exp_badbandit", "active_s0/bandit.jsonl", "{broken\n"),
                            ("exp_myreport", "report.md", "my own notes")):
        shutil.copytree(exp, d / name)
        (d / name / rel).write_text(text)
    (d / "exp_foreign").mkdir()
    (d / "exp_foreign" / "thesis.tex").write_text("precious")
    return d


DATASETS_BAD = ["missing.h5", "somedir", "empty.h5", "fake.h5", "trunc.h5", "pickle.h5", "other.h5", "flipped.h5",
                "ver_str.h5", "ver_list.h5", "ver_float.h5", "ver_future.h5", "config_bad.h5", "config_list.h5",
                "commit_big.h5", "commit_neg.h5", "no_commit.h5", "no_grasps.h5", "no_format.h5", "model.pt", "words.txt"]
MODELS_BAD = ["missing.pt", "somedir", "text.pt", "good.h5", "m_badcfg.pt", "m_ver1str.pt", "m_nan.pt", "m_future.pt", "m_kind.pt",
              "m_members.pt",
              "m_nostate.pt", "m_foreign.pt", "m_tensor.pt", "m_hostile.pt", "m_rawpickle.pt", "m_trunc.pt", "m_empty.pt"]
OUT_FILES_BAD = ["somedir", "words.txt/x", "/proc/activegrasp_x", "x" * 300]  # a folder, under a file, unwritable, too long
OBJECT_DIRS_BAD = ["missing_dir", "words.txt", "objs_mass", "objs_negmass", "objs_str", "objs_top", "objs_json", "objs_list",
                   "objs_missing_mesh", "objs_empty", "objs_garbage", "objs_nofaces", "objs_nanmesh", "objs_mm", "objs_tiny",
                   "objs_stl", "objs_urdf", "objs_sub"]
COUNT_BAD = ["0", "-1", "1e20", "100000000000000000000", "abc", "", "1.5", "nan"]
FLOAT_POS_BAD = ["0", "-1", "nan", "inf", "-inf", "abc"]
FLOAT_NONNEG_BAD = ["-1", "nan", "inf", "abc"]
SEED_BAD = ["-1", str(2**63), "abc", "1.5"]
DEVICE_BAD = ["tpu", "cuda:x", "cuda:99", "cuda:-1", ""]

BASE = {
    "collect": ["collect", "--objects", "can_01", "--scenes-per-object", "1", "--grasps-per-scene", "1", "--out", "{d}/new.h5", "--quiet"],
    "info": ["info", "{d}/good.h5"],
    "train": ["train", "--data", "{d}/good.h5", "--out", "{d}/new.pt", "--epochs", "1", "--ae-epochs", "1", "--quiet"],
    "evaluate": ["evaluate", "--model", "{d}/model.pt", "--objects", "mug", "--poses-per-object", "1", "--quiet"],
    "plan": ["plan", "--model", "{d}/model.pt", "--object", "mug", "--quiet"],
    "active": ["active", "--model", "{d}/model.pt", "--data", "{d}/good.h5", "--out", "{d}/newrun", "--rounds", "1",
               "--queries-per-round", "1", "--quiet"],
    "entropy": ["entropy", "--data", "{d}/good.h5"],
    "experiment": ["experiment", "--scale", "tiny", "--out", "{d}/newexp", "--quiet"],
    "report": ["report", "{d}/exp_ok"],
    "screen": ["screen", "{d}/exp_ok", "--out", "{d}/newscreen", "--quiet"],
    "render": ["render", "--object", "mug", "--grasps", "1", "--out", "{d}/pics", "--quiet"],
    "objects": ["objects"],
}


def _with(cmd: str, flag: str, value: str) -> list[str]:
    """The base command of ``cmd`` with ``flag`` set to ``value`` (replaced if the base has it, else added;
    a positional argument when ``flag`` is "")."""
    args = list(BASE[cmd])
    if flag == "":
        return [args[0], value, *args[2:]]
    if flag in args:
        i = args.index(flag)
        args[i + 1] = value
        return args
    return [*args, flag, value]


def _paths(names):
    return [n if n.startswith("/") else "{d}/" + n for n in names]


def _cases() -> list[tuple[str, str, list[str]]]:
    """(command, option, argv) rows."""
    rows: list[tuple[str, str, list[str]]] = []

    def add(cmd: str, flag: str, values) -> None:
        rows.extend((cmd, flag or "<positional>", _with(cmd, flag, v)) for v in values)

    def raw(cmd: str, name: str, argv: list[str]) -> None:
        rows.append((cmd, name, argv))

    objdir_cmds = ("collect", "evaluate", "render", "objects", "experiment")
    for cmd in objdir_cmds:
        add(cmd, "--objects-dir", _paths(OBJECT_DIRS_BAD) if cmd in ("objects", "collect") else _paths(OBJECT_DIRS_BAD[:4]))
        add(cmd, "--cache-dir", ["{d}/words.txt"])
    for cmd in ("collect", "evaluate", "active", "experiment"):
        add(cmd, "--workers", COUNT_BAD[:5] + ["100000"])
        add(cmd, "--backend", ["bogus", "Ray"])
    for cmd in ("collect", "train", "evaluate", "plan", "active", "entropy", "experiment"):
        add(cmd, "--seed", SEED_BAD)
    for cmd in ("train", "evaluate", "plan", "active", "experiment"):
        add(cmd, "--device", DEVICE_BAD)
    for cmd in ("evaluate", "plan", "active"):
        add(cmd, "--prior-weight", FLOAT_NONNEG_BAD)
        add(cmd, "--starts", COUNT_BAD[:4])
        add(cmd, "--max-iter", COUNT_BAD[:4])
        add(cmd, "--position-margin", FLOAT_POS_BAD[:4])
        add(cmd, "--max-replans", COUNT_BAD[:4])
        add(cmd, "--pessimism", FLOAT_NONNEG_BAD)
        add(cmd, "--candidates", ["-1", "1e20", "abc", "1.5"])
    for cmd in ("evaluate", "plan", "active"):
        add(cmd, "--model", _paths(MODELS_BAD) if cmd == "plan" else _paths(MODELS_BAD[:8] + ["m_hostile.pt"]))

    # collect
    add("collect", "--objects", ["no_such_object", "", ",", "can_01,,can_01", "dir", "test,nope"])
    add("collect", "--scenes-per-object", COUNT_BAD)
    add("collect", "--grasps-per-scene", COUNT_BAD)
    add("collect", "--planner", ["bogus", ""])
    add("collect", "--out", _paths(["fake.h5", "trunc.h5", "empty.h5", "other.h5", "config_bad.h5", "ver_future.h5",
                                    "model.pt", "words.txt", "pickle.h5"] + OUT_FILES_BAD))
    add("collect", "--ray-address", ["nonsense"])
    # info
    add("info", "", _paths(DATASETS_BAD))
    # train
    add("train", "--data", _paths(DATASETS_BAD))
    add("train", "--out", _paths(["text.pt", "good.h5", "lonely.pt", "model.pt", "words.txt"] + OUT_FILES_BAD))
    add("train", "--epochs", COUNT_BAD[:5])
    add("train", "--batch-size", COUNT_BAD[:5])
    add("train", "--prior-batch-size", COUNT_BAD[:4])
    add("train", "--lr", FLOAT_POS_BAD)
    add("train", "--prior-lr", FLOAT_POS_BAD[:4])
    add("train", "--ae-epochs", ["-1", "1e20", "abc"])
    add("train", "--ae-lr", FLOAT_POS_BAD[:4])
    add("train", "--encoder", _paths(["missing.pt", "text.pt", "good.h5", "m_nan.pt", "m_hostile.pt"]))
    add("train", "--heldout-fraction", ["-0.1", "1", "1.5", "nan", "abc"])
    add("train", "--heldout-objects", ["no_such_object", "can_01"])
    add("train", "--class-weight", ["bogus"])
    add("train", "--prior-data", ["bogus"])
    add("train", "--ensemble", COUNT_BAD[:5] + ["65"])
    # evaluate
    add("evaluate", "--objects", ["no_such_object", "", ","])
    add("evaluate", "--poses-per-object", COUNT_BAD[:5])
    add("evaluate", "--out", _paths(["good.h5", "text.pt", "model.pt", "words.txt"] + OUT_FILES_BAD))
    raw("evaluate", "--planner", ["evaluate", "--planner", "bogus", "--objects", "mug"])
    raw("evaluate", "--model+--planner", ["evaluate", "--planner", "heuristic", "--model", "{d}/model.pt", "--objects", "mug"])
    raw("evaluate", "<none>", ["evaluate", "--objects", "mug"])
    add("evaluate", "--extra-tests", ["wobble", "shake,shake", "", "six_direction,none"])
    # plan
    add("plan", "--object", ["no_such_object", ""])
    add("plan", "--scene-seed", SEED_BAD)
    add("plan", "--render", _paths(["picture.png", "good.h5"] + OUT_FILES_BAD))
    rows.extend(("plan", "--cloud", ["plan", "--model", "{d}/model.pt", "--cloud", c, "--quiet"])
                for c in _paths(["missing.npy", "somedir", "cloud_complex.npy", "cloud_2d.npy", "cloud_empty.npy", "cloud_nan.npy",
                                 "cloud_str.npy", "cloud_object.npy", "cloud_one.npy", "cloud_text.ply", "cloud_text.pcd",
                                 "cloud.xyz", "words.txt", "good.h5"]))
    rows.extend(("plan", "--camera-pose", ["plan", "--model", "{d}/model.pt", "--cloud", "{d}/cloud.npy", "--camera-pose", p, "--quiet"])
                for p in _paths(["missing.npy", "pose.npy", "pose_words.txt", "pose_empty.txt", "pose_3x3.npy",
                                 "pose_scaled.npy", "pose_nan.npy"]))
    raw("plan", "--object+--cloud", ["plan", "--model", "{d}/model.pt", "--object", "mug", "--cloud", "{d}/cloud.npy"])
    raw("plan", "<none>", ["plan", "--model", "{d}/model.pt"])
    raw("plan", "--camera-pose alone", ["plan", "--model", "{d}/model.pt", "--object", "mug", "--camera-pose", "{d}/pose_3x3.npy"])
    # active
    add("active", "--data", _paths(DATASETS_BAD[:8] + ["ver_future.h5", "model.pt"]))
    add("active", "--out", _paths(["run_foreign", "run_badjson", "run_otherformat", "run_version", "words.txt", "good.h5"] +
                                  OUT_FILES_BAD[1:]))
    add("active", "--objects", ["no_such_object", ""])
    for flag in ("--rounds", "--queries-per-round", "--full-update-every", "--epochs", "--batch-size", "--object-every"):
        add("active", flag, COUNT_BAD[:4])
    add("active", "--lr", FLOAT_POS_BAD[:4])
    add("active", "--strategy", ["bogus"])
    add("active", "--plan-ahead", ["yes", ""])
    raw("active", "--plan-ahead on with --recipe paper", [*BASE["active"], "--recipe", "paper", "--plan-ahead", "on"])
    add("active", "--ucb-c", FLOAT_NONNEG_BAD)
    add("active", "--squash-base", ["0", "1", "-2", "nan", "inf"])
    for flag in ("--success-offset", "--uncertainty-offset", "--explore-offset"):
        add("active", flag, ["nan", "inf"])
    # entropy
    add("entropy", "--data", _paths(DATASETS_BAD))
    add("entropy", "--reference", _paths(DATASETS_BAD[:6] + ["model.pt"]))
    add("entropy", "--subsets", COUNT_BAD[:4])
    # experiment
    add("experiment", "--scale", ["huge", ""])
    add("experiment", "--recipe", ["bogus", ""])
    add("experiment", "--initial-sets", ["0", "x", "101"])
    add("experiment", "--out", _paths(["exp_foreign", "words.txt", "exp_badstages", "exp_badconfig", "exp_badjson",
                                       "exp_stagelist", "exp_myreport", "good.h5"] + OUT_FILES_BAD[1:]))
    add("experiment", "--seeds", COUNT_BAD[:5] + ["1000"])
    add("experiment", "--poses", COUNT_BAD[:5] + ["100000"])
    add("experiment", "--test-objects", ["novel_can_00", "a,,b", "x,x", ""])  # without --objects-dir; empty names
    # report
    add("report", "", _paths(["missing", "words.txt", "somedir", "exp_foreign", "exp_badstages", "exp_badconfig", "exp_badjson",
                              "exp_stagelist", "exp_badeval", "exp_evalshape", "exp_badentropy", "exp_badarms", "exp_badbandit",
                              "exp_myreport", "good.h5"]))
    # screen (exp_ok is a whole experiment, not a seed part: refused too)
    add("screen", "", _paths(["missing", "words.txt", "somedir", "exp_ok", "exp_foreign", "exp_badstages", "exp_badjson", "good.h5"]))
    add("screen", "--variants", ["bogus", "", ",", "default,nope"])
    add("screen", "--seeds", ["x", "0,0", "-1", "", "1.5", "9"])
    add("screen", "--workers", COUNT_BAD[:4])
    add("screen", "--device", DEVICE_BAD[:2])
    add("screen", "--out", _paths(["words.txt", "good.h5", "exp_foreign"]))
    raw("screen", "--summary-only", ["screen", "{d}/exp_ok", "--out", "{d}/newscreen", "--summary-only"])
    # render
    add("render", "--object", ["no_such_object", ""])
    add("render", "--scene-seed", SEED_BAD)
    add("render", "--grasps", COUNT_BAD[:5])
    add("render", "--out", _paths(["words.txt", "good.h5"] + OUT_FILES_BAD[1:]))
    # objects
    add("objects", "--set", ["bogus", "Novel"])
    add("evaluate", "--objects", ["novel_nope"])
    return rows


CASES = _cases()
_seen: set[tuple[str, str]] = set()
PARAMS, PARAMS_EXP = [], []
for i, (cmd, flag, argv) in enumerate(CASES):
    first = (cmd, flag) not in _seen
    _seen.add((cmd, flag))
    needs_experiment = any("{d}/exp_" in a for a in argv)
    (PARAMS_EXP if needs_experiment else PARAMS).append(
        pytest.param(argv, id=f"{cmd} {flag} #{i}", marks=() if first else pytest.mark.slow))


def _state(d: Path) -> dict:
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir" for p in d.rglob("*")}


@pytest.mark.parametrize("argv", PARAMS)
def test_bad_input_exits_2_in_one_line_and_touches_nothing(files, argv):
    _check_bad_input(files, argv)


@pytest.mark.parametrize("argv", PARAMS_EXP)
def test_bad_experiment_folders_exit_2_in_one_line_and_touch_nothing(exp_files, argv):
    _check_bad_input(exp_files, argv)


def _check_bad_input(files: Path, argv: list[str]) -> None:
    before = _state(files)
    args = [a.replace("{d}", str(files)) for a in argv]
    p = cli_in_process(args, cwd=files)  # the CLI's entry point in this process: the user's exit code and output
    assert p.escaped is None, f"a traceback: {p.escaped!r}"
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, (args, p.returncode, p.stderr[-2000:])
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr[-2000:]
    after = _state(files)
    assert after == before, ("files changed", sorted(set(after.items()) ^ set(before.items()))[:5])
    assert not (files / PWNED).exists(), "a pickle ran"


def test_the_table_covers_every_command():
    from activegrasp.cli.main import COMMANDS

    assert {c for c, _, _ in CASES} == set(COMMANDS)
    assert len(CASES) >= 300
