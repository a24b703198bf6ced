"""The executor protocol: results in job order, the same for any worker count, workers that live
across calls; and the named per-scene random streams."""

import os

import numpy as np
import pytest

from activegrasp.errors import ParameterError
from activegrasp.pipeline.backends import make_executor
from activegrasp.pipeline.executor import LocalExecutor
from activegrasp.rng import SceneStreams


class FakeRunner:
    """A runner whose result depends only on the job (and says which process ran it)."""

    def __init__(self, offset: int = 0) -> None:
        self.offset = offset
        self.calls = 0

    def run(self, job: int) -> tuple[int, int, int]:
        self.calls += 1
        return job * job + self.offset, os.getpid(), self.calls


def _make_runner():
    return FakeRunner(7)


class SlowRunner(FakeRunner):
    """A fake runner whose jobs take 50 ms (so that a worker can be killed mid-run)."""

    def run(self, job: int) -> tuple[int, int, int]:
        import time

        time.sleep(0.05)
        return super().run(job)


def _make_slow_runner():
    return SlowRunner(7)


class DyingRunner(FakeRunner):
    """A fake runner whose process dies (as in a native crash) on the jobs in ``KILLERS``."""

    KILLERS = (5,)

    def run(self, job: int) -> tuple[int, int, int]:
        if job in self.KILLERS or (job >= 100 and job < 103):
            os._exit(3)
        return super().run(job)


def _make_dying_runner():
    return DyingRunner(7)


class RaisingRunner(FakeRunner):
    """A fake runner that raises the package's own ParameterError on job 3."""

    def run(self, job: int) -> tuple[int, int, int]:
        if job == 3:
            raise ParameterError("grasps_per_scene", "must be positive, got -3")
        return super().run(job)


def _make_raising_runner():
    return RaisingRunner(7)


@pytest.mark.parametrize("workers", [1, 2])
def test_results_come_in_job_order(workers):
    jobs = list(range(25))[::-1]
    with make_executor(_make_runner, workers) as ex:
        out = [r[0] for r in ex.map(jobs)]
    assert out == [j * j + 7 for j in jobs]


def test_workers_live_across_calls_and_executors():
    with LocalExecutor(_make_runner, 2) as ex:
        first = list(ex.map(range(6)))
        second = list(ex.map(range(6)))
    with LocalExecutor(_make_runner, 2) as ex:  # a second executor of the same factory: same workers, same runners
        third = list(ex.map(range(6)))
    pids = {r[1] for r in first} | {r[1] for r in second} | {r[1] for r in third}
    assert os.getpid() not in pids and len(pids) <= 2
    for pid in pids:  # each worker's runner kept its state
        calls = [[r[2] for r in rs if r[1] == pid] for rs in (first, second, third)]
        seen = [c for c in calls if c]
        assert all(max(a) < min(b) for a, b in zip(seen, seen[1:], strict=False))


def test_a_worker_that_dies_is_replaced_and_its_jobs_run_again():
    with LocalExecutor(_make_slow_runner, 2) as ex:
        out = []
        for r in ex.map(range(30)):
            out.append(r)
            if len(out) == 3:
                os.kill(r[1], 9)
        assert ex.restarts == 1
    assert [r[0] for r in out] == [j * j + 7 for j in range(30)]


def test_a_job_that_kills_its_worker_is_yielded_as_worker_died_and_the_rest_run():
    from activegrasp.pipeline.executor import TooManyDeaths, WorkerDied

    with LocalExecutor(_make_dying_runner, 2) as ex:
        out = list(ex.map(range(12)))
        assert isinstance(out[5], WorkerDied) and out[5].job == 5
        assert [r[0] for i, r in enumerate(out) if i != 5] == [j * j + 7 for j in range(12) if j != 5]
        with pytest.raises(TooManyDeaths, match="3 jobs in a row"):  # 100, 101, 102: the machine, not a job
            list(ex.map(range(98, 110)))


def _wait_until_broken(pool, timeout: float = 30.0) -> None:
    import time

    t0 = time.monotonic()
    while not pool._broken:  # the pool's own flag, set by its management thread once it saw the death
        assert time.monotonic() - t0 < timeout, "the pool never noticed its dead worker"
        time.sleep(0.02)


def test_a_pool_whose_worker_died_while_idle_is_replaced_at_the_next_map():
    import signal

    from activegrasp.pipeline import executor

    with LocalExecutor(_make_runner, 2) as ex:
        first = list(ex.map(range(4)))
        os.kill(first[0][1], signal.SIGKILL)  # between two maps, as the OOM killer would between two stages
        _wait_until_broken(executor._POOLS[2])  # deterministic: the next submit meets a broken pool
        second = list(ex.map(range(8)))
        assert ex.restarts == 1 and [r[0] for r in second] == [j * j + 7 for j in range(8)]
        assert first[0][1] not in {r[1] for r in second}
        third = list(ex.map(range(3)))  # and the new pool stays in service
    assert [r[0] for r in third] == [7, 8, 11]


def test_a_worker_raising_parameter_error_reports_that_error_and_the_pool_survives():
    with LocalExecutor(_make_raising_runner, 2) as ex:
        with pytest.raises(ParameterError, match="grasps_per_scene must be positive") as info:
            list(ex.map(range(6)))
        assert info.value.param == "grasps_per_scene" and ex.restarts == 0
        assert [r[0] for r in ex.map([4, 5])] == [23, 32]


def test_every_error_a_worker_may_raise_pickles():
    import inspect
    import pickle

    from activegrasp import errors
    from activegrasp.active.run_folder import RunFolderError
    from activegrasp.pipeline.executor import TooManyDeaths

    classes = [c for _, c in inspect.getmembers(errors, inspect.isclass) if issubclass(c, Exception)]
    classes += [RunFolderError, TooManyDeaths]
    for cls in classes:
        exc = cls("param_name", "is wrong") if cls is ParameterError else cls("something went wrong")
        back = pickle.loads(pickle.dumps(exc))
        assert type(back) is cls and str(back) == str(exc) and back.args == exc.args
    back = pickle.loads(pickle.dumps(ParameterError("workers", "must be positive")))
    assert (back.param, back.problem) == ("workers", "must be positive")


def test_one_worker_runs_here_on_the_given_runner():
    runner = FakeRunner(1)
    with LocalExecutor(_make_runner, 1, runner=runner) as ex:
        out = list(ex.map([1, 2]))
    assert [r[0] for r in out] == [2, 5] and {r[1] for r in out} == {os.getpid()} and runner.calls == 2


def test_bad_worker_counts_and_backends_are_refused():
    with pytest.raises(ParameterError, match="workers"):
        LocalExecutor(_make_runner, 0)
    with pytest.raises(ParameterError, match="backend"):
        make_executor(_make_runner, 1, backend="slurm")


def test_scene_streams_are_named_and_stable():
    s = SceneStreams.from_seed(123)
    assert s == SceneStreams.from_seed(123) and s != SceneStreams.from_seed(124)
    # the stored datasets depend on this order: placement, camera, perception, planner, surface
    assert [s.placement, s.camera, s.perception, s.planner, s.surface] == \
        [int(x) for x in np.random.SeedSequence(123).generate_state(5)]


def test_workers_exit_when_their_driver_is_killed(tmp_path):
    """SIGKILL leaves no one to shut the pool down: the workers notice and exit by themselves."""
    import signal
    import subprocess
    import sys
    import time

    here = os.path.dirname(__file__)
    code = "\n".join([
        "import sys, time",
        f"sys.path.insert(0, {here!r})",
        "from test_executor import _make_runner",
        "from activegrasp.pipeline.executor import LocalExecutor",
        "with LocalExecutor(_make_runner, 2) as ex:",
        "    pids = {r[1] for r in ex.map(range(8))}",
        "    print(' '.join(map(str, pids)), flush=True)",
        "    time.sleep(60)",
    ])
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    pids = [int(x) for x in p.stdout.readline().split()]
    assert pids
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    deadline = time.time() + 10
    alive = pids
    while alive and time.time() < deadline:
        time.sleep(0.2)
        alive = [q for q in pids if _alive(q)]
    assert not alive, f"orphaned workers {alive}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie is gone for our purposes
        return f.read().split()[2] != "Z"


class FakeBrokenPools:
    """A fake of the executor's process pools (`_pool` / `_drop_pool`): the first ``broken`` pools are broken before
    any job reaches them (submit raises, as a pool whose worker died while idle does); later ones run the jobs in a
    thread pool. ``events`` records each submit and each result, to see which jobs were submitted together."""

    def __init__(self, broken: int) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self.broken, self.made, self.events = broken, 0, []
        self.current = None
        self.threads = ThreadPoolExecutor(2)

    def pool(self, workers: int):
        from concurrent.futures.process import BrokenProcessPool

        if self.current is None:
            self.made += 1
            fake = self

            class Pool:
                is_broken = self.made <= self.broken

                def submit(self, fn, *args):
                    if self.is_broken:
                        raise BrokenProcessPool("a fake pool, broken before any job reached it")
                    fake.events.append("submit")
                    f = fake.threads.submit(fn, *args)
                    return _Recorded(f, fake.events)

            self.current = Pool()
        return self.current

    def drop(self, workers: int) -> None:
        self.current = None


class _Recorded:
    def __init__(self, f, events) -> None:
        self.f, self.events = f, events

    def result(self):
        r = self.f.result()
        self.events.append("result")
        return r

    def cancel(self):
        return self.f.cancel()


def test_a_pool_broken_at_submit_is_not_a_job_death_and_three_in_a_row_give_up(monkeypatch):
    """A pool found broken when the jobs are submitted is replaced and every job submitted to the new one at once
    (no job is run alone, as after a death, none is blamed); three such pools in a row give up, naming why."""
    from activegrasp.pipeline import executor

    fake = FakeBrokenPools(broken=1)
    monkeypatch.setattr(executor, "_pool", fake.pool)
    monkeypatch.setattr(executor, "_drop_pool", fake.drop)
    with LocalExecutor(_make_runner, 2) as ex:
        got = list(ex.map(range(3)))
    assert [r[0] for r in got] == [7, 8, 11] and ex.restarts == 1
    assert fake.events == ["submit"] * 3 + ["result"] * 3  # all three submitted together after the replacement
    fake = FakeBrokenPools(broken=3)
    monkeypatch.setattr(executor, "_pool", fake.pool)
    monkeypatch.setattr(executor, "_drop_pool", fake.drop)
    with LocalExecutor(_make_runner, 2) as ex:
        with pytest.raises(executor.TooManyDeaths, match="broke 3 times before a job ran"):
            list(ex.map(range(3)))
    assert fake.made == 3 and fake.events == []


def test_a_driver_exits_promptly_with_a_worker_still_busy_and_leaves_no_worker_behind():
    """At exit the pools are shut down before the interpreter joins their threads: a worker still busy
    after the grace period is killed (it used to be waited for; one blocked writing a result no one
    read hung the exit for good)."""
    import subprocess
    import sys
    import time

    code = "\n".join([
        "import time",
        "from activegrasp.pipeline import executor",
        "executor.EXIT_GRACE_S = 0.5",
        "pool = executor._pool(2)",
        "busy = pool.submit(time.sleep, 120)",
        "while not busy.running(): time.sleep(0.05)",
        "print(' '.join(str(p) for p in pool._processes), flush=True)",
    ])
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=100)
    took = time.monotonic() - t0
    assert p.returncode == 0, p.stderr[-2000:]
    pids = [int(x) for x in p.stdout.split()]
    assert pids and took < 90, took  # not the 120 s of the busy job
    deadline = time.time() + 10
    while (alive := [q for q in pids if _alive(q)]) and time.time() < deadline:
        time.sleep(0.2)
    assert not alive, f"workers left running {alive}"
