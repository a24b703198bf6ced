"""Crash safety: ``collect``, ``active`` and ``experiment`` SIGKILLed at random moments (the moment drawn
from a seeded generator, several kills in a row), every file readable after each kill, then run again
to the end: the same records as an uninterrupted run, none lost, none duplicated, no temporary file
left. The default run takes one seed per command; ``make test-all`` the rest."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from activegrasp.data.store import open_for_reading, read_table
from activegrasp.errors import DatasetError
from activegrasp.models.grasp_model import encoder_digest, load_model
from conftest import last_json
from conftest import run_cli as run
from test_active import ACTIVE_ARGS, _same_run
from test_collect import SMALL, _same_data

KILLS = 3
TEMPORARY = (".tmp", ".creating", ".recovering")


def _seeds(n: int):
    return [pytest.param(s, marks=() if s == 0 else pytest.mark.slow) for s in range(n)]


def _readable(folder: Path) -> int:
    """Open every file a run keeps (datasets, models, JSON, logs); returns how many. Temporary files
    of an atomic write are not a run's files. A JSON-lines log may end in a partial line (the line
    being written at the kill): it is rewritten from the dataset on resume."""
    n = 0
    for p in sorted(folder.rglob("*") if folder.is_dir() else [folder]):
        if not p.is_file() or p.name.endswith(TEMPORARY):
            continue
        if p.suffix == ".h5":
            with open_for_reading(p) as f:
                read_table(f, "grasps")
        elif p.suffix == ".pt" and p.parent.name == "encoders":  # an encoder stored once: whole, with its digest
            assert encoder_digest(torch.load(p, weights_only=True)["state_dict"]) == p.stem.removeprefix("encoder_"), p
        elif p.suffix == ".pt":
            load_model(p)
        elif p.suffix == ".json":
            json.loads(p.read_text())
        elif p.suffix == ".jsonl":
            lines = p.read_text().split("\n")
            for line in lines[:-1]:
                json.loads(line)
        n += 1
    return n


def _committed(out: Path) -> dict[Path, int]:
    """Committed scenes of every dataset under ``out`` (or of ``out`` itself)."""
    counts = {}
    for p in sorted(out.rglob("*.h5") if out.is_dir() else [out] if out.is_file() else []):
        with open_for_reading(p) as f:
            counts[p] = int(f["commit"][0])
    return counts


def _kill_when_partial(args: list[str], out: Path, total: dict[str, int], timeout: float = 120.0) -> dict[Path, int]:
    """Start ``args`` and SIGKILL it as soon as a dataset under ``out`` is partly committed (0 < committed <
    ``total[name]``); returns the commit counts seen after the kill."""
    proc = subprocess.Popen([sys.executable, "-m", "activegrasp", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        try:
            seen = _committed(out)
        except (OSError, KeyError, DatasetError):  # a file being created or written: look again
            seen = {}
        if any(0 < c < total.get(p.name, 0) for p, c in seen.items()):
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run finished before it was partly written"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    _readable(out)
    return _committed(out)


def _kill_and_resume(args: list[str], out: Path, t_ref: float, seed: int, finished: dict | None = None,
                     partial: dict[str, int] | None = None, kills: int = KILLS) -> list[float]:
    """Start ``args``, SIGKILL it at a random moment, check every file; ``kills`` times; then run it to
    the end. Returns the kill moments [s]; ``finished`` collects the experiment stages done at a kill.
    With ``partial`` (dataset name -> its committed scenes at the end), some kill must leave a dataset
    partly written, so that the resume starts from partial data, not from nothing or a finished file:
    when no random moment did, one more kill is timed by the dataset's progress."""
    rng = np.random.default_rng(seed)
    moments, at_kills = [], []
    scale = 1.0  # halved when the first run finished before its moment (a machine faster now than for t_ref)
    while len(moments) < kills:
        at = float(rng.uniform(0.1, 0.9) * t_ref * scale)
        proc = subprocess.Popen([sys.executable, "-m", "activegrasp", *args], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            proc.wait(timeout=at)
            if moments or scale < 0.2:
                break  # it finished before the moment came: nothing more to kill
            shutil.rmtree(out) if out.is_dir() else out.unlink(missing_ok=True)  # again from nothing, sooner
            scale /= 2
            continue
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # the driver and its workers at once, as a lost machine
            proc.wait()
        moments.append(round(at, 2))
        if out.exists():
            _readable(out)
            at_kills.append(_committed(out))
        if finished is not None and (out / "stages.json").is_file():
            finished.update(json.loads((out / "stages.json").read_text()))
    assert moments, "the run finished before the first kill: nothing was tested"
    if partial is not None and not any(0 < c < partial.get(p.name, 0) for k in at_kills for p, c in k.items()):
        # no random moment fell inside the writing: start again from nothing, kill once partly written
        shutil.rmtree(out) if out.is_dir() else out.unlink(missing_ok=True)
        at_kills.append(_kill_when_partial(args, out, partial))
        moments.append("at partial progress")
    p = run(*args, check=False)
    assert p.returncode == 0, (moments, p.stderr[-3000:])
    assert not [q for q in (out.rglob("*") if out.is_dir() else []) if q.name.endswith(TEMPORARY)], moments
    if partial is not None:
        final = _committed(out)
        assert {p.name: c for p, c in final.items()} == partial, "the resumed datasets differ in size from the reference"
        cuts = [(p.name, c, final[p]) for k in at_kills for p, c in k.items() if 0 < c < final[p]]
        assert cuts, ("no kill left a partly written dataset", moments, at_kills)
    return moments


def _timed(*args) -> float:
    """The reference run's time, as a subprocess: the killed runs are subprocesses, start-up included."""
    t0 = time.perf_counter()
    run(*args, subprocess_=True)
    return time.perf_counter() - t0


# ---------------------------------------------------------------------------------------------- collect

COLLECT = ["collect", "--objects", ",".join(SMALL["objects"]), "--scenes-per-object", str(SMALL["scenes_per_object"]),
           "--grasps-per-scene", str(SMALL["grasps_per_scene"]), "--seed", str(SMALL["seed"]), "--quiet"]


@pytest.fixture(scope="module")
def collect_ref(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref.h5"
    return out, _timed(*COLLECT, "--out", str(out), "--workers", "2")


@pytest.mark.parametrize("seed", _seeds(4))
def test_collect_killed_at_random_moments(collect_ref, tmp_path, seed):
    ref, t_ref = collect_ref
    out = tmp_path / "killed.h5"
    _kill_and_resume([*COLLECT, "--out", str(out), "--workers", "2"], out, t_ref, seed,
                     partial={out.name: _committed(ref)[ref]})
    _same_data(ref, out)


# ----------------------------------------------------------------------------------------------- active

@pytest.fixture(scope="module")
def active_ref(tiny_model, tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "run"
    base = ["active", "--model", str(tiny_model[0]), "--data", str(tiny_dataset), *ACTIVE_ARGS]
    return base, out, _timed(*base, "--out", str(out))


@pytest.mark.parametrize("seed", _seeds(4))
def test_active_killed_at_random_moments(active_ref, tmp_path, seed):
    base, ref, t_ref = active_ref
    out = tmp_path / "killed"
    _kill_and_resume([*base, "--out", str(out), "--workers", str(1 + seed % 2)], out, t_ref, 100 + seed,
                     partial={"active.h5": _committed(ref / "active.h5")[ref / "active.h5"]})
    _same_run(ref, out)


# ------------------------------------------------------------------------------------------- experiment

def _relative(text: str, root: Path) -> str:
    return text.replace(str(root), "<experiment>")


def _strip_times(x, root: Path | None = None):
    """A JSON value without its wall-clock entries (keys naming a time or a speed), file paths and file
    digests (an HDF5 file's bytes hold its wall-clock columns)."""
    if isinstance(x, dict):
        return {k: _strip_times(v, root) for k, v in x.items()
                if not ("time" in k or k.endswith("_s") or "path" in k or "file" in k or "sha256" in k
                        or k in ("out", "final_model", "dir"))}
    if isinstance(x, list):
        return [_strip_times(v, root) for v in x]
    if isinstance(x, str) and root is not None:
        return _relative(x, root)
    return x


def _same_experiment(a: Path, b: Path) -> int:
    """Every dataset, model, result and log of experiment ``a`` equals ``b``'s (timings aside)."""
    n = 0
    for p in sorted(a.rglob("*")):
        rel = p.relative_to(a)
        if not p.is_file() or rel.parts[0] == "figures" or p.suffix in (".png", ".md", ".html", ".csv") or rel.name == "stages.json":
            continue
        q = b / rel
        assert q.is_file(), f"{rel} is missing"
        if p.suffix == ".h5":
            _same_records(p, q, a, b)
        elif p.suffix == ".pt":
            sa = torch.load(p, weights_only=True)["state_dict"]
            sb = torch.load(q, weights_only=True)["state_dict"]
            assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa), f"{rel}: weights differ"
        elif p.suffix == ".json":
            assert _strip_times(json.loads(p.read_text()), a) == _strip_times(json.loads(q.read_text()), b), f"{rel} differs"
        elif p.suffix == ".jsonl":
            la = [_strip_times(json.loads(x), a) for x in p.read_text().splitlines()]
            lb = [_strip_times(json.loads(x), b) for x in q.read_text().splitlines()]
            assert la == lb, f"{rel} differs"
        n += 1
    return n


def _same_records(a: Path, b: Path, root_a: Path, root_b: Path) -> None:
    """Two datasets hold the same records and request (an active run's request names the SHA-256 of
    its heuristic files, which differ where their wall-clock columns do)."""
    import h5py

    from activegrasp.data.store import GRASP_COLUMNS, SCENE_COLUMNS, TIMING_COLUMNS

    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        ca, cb = (_strip_times(json.loads(f.attrs["config"]), r) for f, r in ((fa, root_a), (fb, root_b)))
        assert ca == cb, f"{a.name}: the requests differ"
        for group, cols in (("scenes", SCENE_COLUMNS), ("grasps", GRASP_COLUMNS)):
            for c in cols:
                if c.name not in TIMING_COLUMNS:
                    x, y = fa[group][c.name][:], fb[group][c.name][:]
                    assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), f"{a.name}: {group}/{c.name} differs"


EXPERIMENT = ["experiment", "--scale", "tiny", "--quiet"]


@pytest.mark.parametrize("seed", _seeds(3))
def test_experiment_killed_at_random_moments(tiny_experiment, tmp_path, seed):
    """Against the uninterrupted tiny experiment; the stages finished at a kill are never redone."""
    ref, _, t_ref = tiny_experiment
    out = tmp_path / "killed"
    finished: dict = {}
    # two kills in the default run (the experiment is the suite's longest run), three in the slow seeds
    moments = _kill_and_resume([*EXPERIMENT, "--out", str(out)], out, t_ref, 200 + seed, finished, kills=2 if seed == 0 else KILLS)
    assert _same_experiment(ref, out) > 30, moments
    stages = json.loads((out / "stages.json").read_text())
    assert all(stages[k] == v for k, v in finished.items()), (moments, sorted(finished))
    r = last_json(run(*EXPERIMENT, "--out", str(out), "--json"))  # finished: nothing is redone
    assert set(r["stages"]) == set(json.loads((ref / "stages.json").read_text()))


ROBOTS_DIR = Path(__file__).resolve().parents[2] / "shared" / "robots"


@pytest.mark.slow
@pytest.mark.skipif(not (ROBOTS_DIR / "wonik_allegro" / "right_hand.xml").is_file(), reason="no robot models in ../shared/robots")
def test_robot_world_experiment_killed_at_random_moments(tmp_path, monkeypatch):
    """The tiny experiment in the robot world (--robot): killed twice at random moments and resumed, the same
    records as an uninterrupted run."""
    monkeypatch.delenv("MENAGERIE_ROOT", raising=False)
    robot = [*EXPERIMENT, "--robot", "allegro-iiwa14", "--robots-dir", str(ROBOTS_DIR)]
    ref = tmp_path / "ref"
    t_ref = _timed(*robot, "--out", str(ref))
    out = tmp_path / "killed"
    finished: dict = {}
    moments = _kill_and_resume([*robot, "--out", str(out)], out, t_ref, 300, finished, kills=2)
    assert _same_experiment(ref, out) > 30, moments
    meta = json.loads((out / "experiment.json").read_text())["config"]
    assert meta["robot"] == "allegro-iiwa14" and len(meta["robot_models"]) == 2 and "robots_dir" not in meta
