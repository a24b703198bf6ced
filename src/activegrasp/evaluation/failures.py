"""Why an evaluated grasp failed, from its stored scene record: one reason per failed attempt, so that a
planner's failures can be told apart (it found no plan, the hand missed or let go, the object slid)."""

from __future__ import annotations

FAILURE_REASONS = {
    "no plan": "every planned grasp collided (no collision-free preshape and approach was found)",
    "infeasible": "the executed grasp's preshape or approach collides",
    "fault": "the trial was stopped (unstable physics, over its time budget, or its worker died)",
    "no contact": "no hand link touches the object after the lift: missed, or it slipped out and fell",
    "slipped": "still touched after the lift but less than 0.10 m up: it slid in the hand or was pushed",
}
"""The reasons, in the order they are checked, with what each means."""


def failure_reason(scene: dict) -> str | None:
    """The reason a scene's attempt failed (a key of :data:`FAILURE_REASONS`), or None for a success."""
    if scene.get("success"):
        return None
    if scene.get("planning_failure"):
        return "no plan"
    if not scene.get("feasible", 1):
        return "infeasible"
    if scene.get("fault") or scene.get("unstable"):
        return "fault"
    if not scene.get("n_contacts"):
        return "no contact"
    return "slipped"


def failure_counts(scenes: list[dict]) -> dict:
    """Attempts, successes and the failures by reason (every reason present, zeros included)."""
    counts = dict.fromkeys(FAILURE_REASONS, 0)
    for s in scenes:
        reason = failure_reason(s)
        if reason is not None:
            counts[reason] += 1
    return {"n": len(scenes), "successes": sum(bool(s.get("success")) for s in scenes), "reasons": counts}
