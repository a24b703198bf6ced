"""Plans ahead (recipe ``plan_ahead``): round r + 1 planned with the model before round r's update, during it.
Another algorithm than the chain, exactly one update staler; the same records wherever the queries are planned and
after a kill anywhere. Fake oracles: no physics."""

import h5py
import pytest

from activegrasp.active import run_active
from activegrasp.active.recipes import recipe
from activegrasp.errors import ParameterError
from test_active import FakeOracle, _same_run
from test_active_recipes import FakeWorkersOracle, _cfg

AHEAD = {"plan_ahead": True}


def _hashes(run_dir):
    with h5py.File(run_dir / "active.h5", "r") as f:
        g = f["grasps"]
        return [h.decode() for h in g["model_hash"][:]], list(g["round"][:]), g["config"][:]


@pytest.fixture(scope="module")
def chain_and_ahead(tiny_model, tiny_dataset, tmp_path_factory):
    root = tmp_path_factory.mktemp("ahead")
    for name, changes in (("chain", {}), ("ahead", AHEAD)):
        run_active(_cfg(recipe_changes=changes), tiny_model[0], [str(tiny_dataset)], root / name, FakeOracle(), quiet=True)
    return root / "chain", root / "ahead"


def test_each_round_is_planned_by_the_model_before_the_last_update(chain_and_ahead):
    """Rounds 0 and 1 by the initial model, round r >= 2 by the checkpoint of round r - 2's update: the chain's round
    0 and its round 1 model plan the same, from there on the runs part."""
    chain, ahead = chain_and_ahead
    (hc, rounds, qc), (ha, _, qa) = _hashes(chain), _hashes(ahead)
    first = {r: h for h, r in zip(hc, rounds, strict=True)}  # round -> the chain's planning model
    by_round = {r: h for h, r in zip(ha, rounds, strict=True)}
    assert by_round[0] == by_round[1] == first[0]
    assert by_round[2] == first[1]  # the checkpoint after update 0 is the same in both runs (the same round 0)
    assert by_round[3] != first[2] and len(set(by_round.values())) == 3
    same_round_0 = [i for i, r in enumerate(rounds) if r == 0]
    assert (qa[same_round_0] == qc[same_round_0]).all()
    assert not (qa == qc).all()


def test_plans_ahead_in_the_workers_are_the_drivers(chain_and_ahead, tiny_model, tiny_dataset, tmp_path):
    """Planned in the (fake) workers, during the update: the same rows, logs and model as in the driver."""
    oracle = FakeWorkersOracle()
    run_active(_cfg(recipe_changes=AHEAD), tiny_model[0], [str(tiny_dataset)], tmp_path / "w", oracle, quiet=True)
    assert oracle.planned == 16
    _same_run(chain_and_ahead[1], tmp_path / "w")


def test_plans_ahead_resume_mid_round_to_the_same_run(chain_and_ahead, tiny_model, tiny_dataset, tmp_path):
    class Dies(FakeOracle):
        def label_first_free(self, jobs, candidates):
            if self.labelled >= 8:  # in round 2, whose plans were made during update 1
                raise KeyboardInterrupt
            return super().label_first_free(jobs, candidates)

    cut = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        run_active(_cfg(recipe_changes=AHEAD), tiny_model[0], [str(tiny_dataset)], cut, Dies(), quiet=True)
    run_active(_cfg(recipe_changes=AHEAD), tiny_model[0], [str(tiny_dataset)], cut, FakeOracle(), quiet=True)
    _same_run(chain_and_ahead[1], cut)


@pytest.mark.parametrize("dies_at", [1, 3])
def test_plans_ahead_resume_after_an_update_killed_to_the_same_run(chain_and_ahead, tiny_model, tiny_dataset, tmp_path,
                                                                   monkeypatch, dies_at):
    """Killed in update 0 or 2, while the next round was being planned: planned again with the same model."""
    import activegrasp.active.journal as journal

    real, calls = journal._update_round, {"n": 0}

    def dies(*a, **kw):
        calls["n"] += 1
        if calls["n"] == dies_at:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(journal, "_update_round", dies)
    cut = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        run_active(_cfg(recipe_changes=AHEAD), tiny_model[0], [str(tiny_dataset)], cut, FakeOracle(), quiet=True)
    monkeypatch.setattr(journal, "_update_round", real)
    run_active(_cfg(recipe_changes=AHEAD), tiny_model[0], [str(tiny_dataset)], cut, FakeOracle(), quiet=True)
    _same_run(chain_and_ahead[1], cut)


def test_plans_ahead_need_rewards_paid_with_the_labels():
    for name, changes in (("paper", {}), ("ensemble", {"judge_scenes": 4, "full_schedule": "step"})):
        with pytest.raises(ParameterError, match="plan_ahead"):
            recipe(name, {**changes, **AHEAD})
    assert recipe("ensemble", AHEAD).plan_ahead
