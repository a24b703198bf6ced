"""The Ray backend behind the executor protocol: the same results as the local pool, job order, and a
worker killed mid-run whose batch runs again on a fresh actor (a private 2-CPU Ray instance)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from activegrasp.pipeline.backends import make_executor  # noqa: E402
from activegrasp.pipeline.executor import Backend  # noqa: E402
from activegrasp.pipeline.ray_executor import RayExecutor, batch_size_for  # noqa: E402
from conftest import last_json  # noqa: E402
from conftest import run_cli as run  # noqa: E402
from test_collect import _same_data  # noqa: E402
from test_executor import _make_dying_runner, _make_runner, _make_slow_runner  # noqa: E402

TESTS = str(Path(__file__).parent)


@pytest.fixture(scope="module")
def ray_session():
    """One private Ray instance for the module (its workers import the tests' fakes)."""
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = TESTS + (os.pathsep + old if old else "")
    from activegrasp.pipeline.ray_executor import start_ray

    started = start_ray(2, None)
    yield
    if started:
        ray.shutdown()
    if old is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = old


def test_ray_results_come_in_job_order_from_long_lived_actors(ray_session):
    jobs = list(range(40))[::-1]
    with make_executor(_make_runner, 2, "ray") as ex:
        first = list(ex.map(jobs))
        second = list(ex.map(range(10)))
    assert [r[0] for r in first] == [j * j + 7 for j in jobs]
    pids = {r[1] for r in first} | {r[1] for r in second}
    assert len(pids) == 2 and os.getpid() not in pids  # two actors, kept across calls
    assert max(r[2] for r in second) > max(r[2] for r in first) // 2  # the runners kept their state


def test_a_killed_actor_has_its_batch_run_again(ray_session):
    jobs = list(range(24))
    with RayExecutor(_make_slow_runner, 2, batch_size=2) as ex:
        victim = ex.actor_pids()[0]
        out = []
        for r in ex.map(jobs):
            out.append(r)
            if len(out) == 3:
                os.kill(victim, signal.SIGKILL)
        assert ex.restarts >= 1
    assert [r[0] for r in out] == [j * j + 7 for j in jobs]


def test_a_job_that_kills_its_actor_is_yielded_as_worker_died(ray_session):
    from activegrasp.pipeline.executor import TooManyDeaths, WorkerDied

    with RayExecutor(_make_dying_runner, 2, batch_size=3) as ex:
        out = list(ex.map(range(12)))
        died = [i for i, r in enumerate(out) if isinstance(r, WorkerDied)]
        assert died == [5], f"jobs yielded as WorkerDied: {died} (restarts {ex.restarts})"  # (named: seen once beside heavy load)
        assert out[5].job == 5
        assert [r[0] for i, r in enumerate(out) if i != 5] == [j * j + 7 for j in range(12) if j != 5]
        with pytest.raises(TooManyDeaths):
            list(ex.map(range(98, 110)))


def test_batches_and_backend_arguments():
    assert batch_size_for(10, 2) == 2 and batch_size_for(10_000, 2) == 16 and batch_size_for(1, 8) == 1
    from activegrasp.errors import ParameterError

    with pytest.raises(ParameterError, match="backend"):
        Backend("slurm")
    with pytest.raises(ParameterError, match="ray_address"):
        Backend("local", "auto")


COLLECT = ["collect", "--objects", "can_01,box_02,bottle_02,jar_00", "--scenes-per-object", "3", "--grasps-per-scene", "2",
           "--quiet", "--json"]


@pytest.fixture(scope="module")
def local_collection(tmp_path_factory):
    out = tmp_path_factory.mktemp("ray") / "local.h5"
    last_json(run(*COLLECT, "--out", str(out), "--workers", "2"))
    return out


def test_ray_collection_equals_the_local_one_record_by_record(local_collection, tmp_path):
    out = tmp_path / "ray.h5"
    r = last_json(run(*COLLECT, "--out", str(out), "--workers", "2", "--backend", "ray"))
    assert r["backend"] == "ray" and r["n_scenes"] == 12
    _same_data(local_collection, out)


def _parent(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("PPid:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _actor_pids(root: int) -> list[int]:
    """The Ray runner actors started under process ``root`` (its raylet's workers): never another test's."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes()
            except OSError:
                continue
            if b"ray::_RunnerActor" in cmd:
                pid = int(d.name)
                while pid > 1 and pid != root:
                    pid = _parent(pid)
                if pid == root:
                    pids.append(int(d.name))
    return pids


@pytest.mark.slow  # 22 s; a job that kills its actor (below) runs by default
def test_a_ray_worker_killed_mid_collection_changes_nothing(local_collection, tmp_path):
    out = tmp_path / "ray_killed.h5"
    proc = subprocess.Popen([sys.executable, "-m", "activegrasp", *COLLECT, "--out", str(out), "--workers", "2",
                             "--backend", "ray"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = None
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None and killed is None:
        pids = _actor_pids(proc.pid)
        if out.is_file() and pids:
            try:
                from activegrasp.data.store import dataset_info

                started = dataset_info(out)["n_scenes"] >= 1
            except Exception:  # the file is being created
                started = False
            if started:
                killed = pids[0]
                os.kill(killed, signal.SIGKILL)
        time.sleep(0.05)
    stdout, stderr = proc.communicate(timeout=300)
    assert killed is not None, "the collection finished before a worker could be killed"
    assert proc.returncode == 0, stderr
    assert json.loads(stdout.strip().splitlines()[-1])["n_scenes"] == 12
    _same_data(local_collection, out)
