"""Why an evaluated attempt failed (evaluation/failures.py): one reason per failure, from the stored scene record."""

from activegrasp.evaluation.failures import FAILURE_REASONS, failure_counts, failure_reason


def test_each_failed_attempt_has_one_reason():
    scenes = [
        {"success": True, "feasible": 1, "n_contacts": 5},
        {"success": False, "planning_failure": True},
        {"success": False, "planning_failure": False, "feasible": 0},
        {"success": False, "planning_failure": False, "feasible": 1, "fault": "unstable", "n_contacts": 3},
        {"success": False, "planning_failure": False, "feasible": 1, "fault": "", "n_contacts": 0, "lift_height": 0.0},
        {"success": False, "planning_failure": False, "feasible": 1, "fault": "", "n_contacts": 2, "lift_height": 0.04},
    ]
    assert [failure_reason(s) for s in scenes] == [None, "no plan", "infeasible", "fault", "no contact", "slipped"]
    c = failure_counts(scenes)
    assert c["n"] == 6 and c["successes"] == 1 and list(c["reasons"]) == list(FAILURE_REASONS)
    assert sum(c["reasons"].values()) == 5
