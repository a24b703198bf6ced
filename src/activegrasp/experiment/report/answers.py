"""The short answers a run's numbers give, one per question, in two or three sentences each: what the report
opens with and what ``docs/results.md`` (``benchmarks/results_page.py``) says of the checked-in runs. They are
written from ``report.json`` alone, so the page and the report cannot say different things of one run."""

from __future__ import annotations

from activegrasp.evaluation.failures import FAILURE_REASONS
from activegrasp.experiment.report.base import PAPER


def pts(c: dict | None, bold: bool = False) -> str:
    """A paired difference in points with its interval, ``+7.6 [+1.5, +13.4]`` (bold when it survives)."""
    if not c:
        return "-"
    ci = c.get("ci95") or [None, None]
    text = (f"{100 * c['difference']:+.1f}" + (f" [{100 * ci[0]:+.1f}, {100 * ci[1]:+.1f}]" if ci[0] is not None else "")
            ).replace("-", "−")
    return f"**{text}**" if bold and survives(c) else text


def pct(r: dict | None) -> str:
    """A pooled rate with its interval over objects x seeds, ``63.5 % [55, 72]``."""
    if not r or r.get("success_rate") is None:
        return "-"
    lo, hi = r["ci95_objects"]
    return f"{100 * r['success_rate']:.1f} % [{100 * lo:.0f}, {100 * hi:.0f}]"


def survives(c: dict | None) -> bool:
    return bool(c) and c.get("verdict") == "survives"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _per_seed(c: dict) -> str:
    return ", ".join(f"{100 * x:+.1f}".replace("-", "−") for x in c.get("per_seed") or [])


def _where(data: dict) -> str:
    return "pooled" if "pooled" in data.get("success", {}) else next(iter(data.get("success", {})), "")


def _scope(data: dict) -> str:
    where = _where(data)
    if where != "pooled":
        return f"on the {where} test set"
    n = sum(len(next(iter(v.values()))) for k, v in data.get("per_object", {}).items() if k != "pooled" and v)
    return f"pooled over the {n} test objects" if n else "pooled over every test set"


def _seeds(data: dict) -> int:
    return len(data.get("success", {}).get(_where(data), {}).get("active", {}).get("per_seed") or []) or 1


def label_points(data: dict) -> dict[int, dict]:
    """Extra labels -> the active - passive difference at equal labels (pooled when the run has several sets)."""
    le = data.get("label_efficiency", {})
    where = "pooled" if "pooled" in le else next(iter(le), None)
    return {int(n): row["active - passive"] for n, row in sorted(le.get(where, {}).items(), key=lambda x: int(x[0]))
            if "active - passive" in row}


def _labels(ns: list[int]) -> str:
    text = [f"{n:,}" for n in ns]
    return text[0] if len(text) == 1 else ", ".join(text[:-1]) + " and " + text[-1]


def equal_labels(data: dict) -> str | None:
    """Are the queries worth more than as many random heuristic labels?"""
    points = label_points(data)
    if not points:
        return None
    up = [n for n, c in points.items() if survives(c) and c["difference"] > 0]
    down = [n for n, c in points.items() if survives(c) and c["difference"] < 0]
    rest = [n for n in points if n not in up and n not in down]
    if len(up) == len(points):
        verdict = f"Yes, at every point ({_labels(up)} labels)"
    elif up:
        verdict = f"Yes at {_labels(up)} labels, not shown at {_labels(rest)}"
    elif down:
        verdict = f"No, random labels are worth more at {_labels(down)}"
    else:
        verdict = "Not shown, no point survives"
    return (f"{verdict}: active − passive given as many random heuristic grasps "
            + ", ".join(pts(c) for c in points.values()) + f" points ({_scope(data)}, {_plural(_seeds(data), 'seed')}).")


def twice_data(data: dict) -> str | None:
    """Is the active model (every query) as good as the passive model on more heuristic data?"""
    c = data.get("differences", {}).get(_where(data), {}).get("active - passive")
    if not c:
        return None
    sz = data["experiment"]["sizes"]
    n_q = sz["rounds"] * sz["queries_per_round"]
    times = sz["n_sets"] / (data["experiment"].get("initial_sets") or sz["initial_sets"])
    more = "twice" if times == 2 else f"{times:g} times"
    s = data["success"][_where(data)]
    verdict = ("Better" if c["difference"] > 0 else "Worse") if survives(c) else "Not separated"
    return (f"{verdict}: the active model ({n_q:,} queries) {pct(s.get('active'))} against passive on {more} the initial "
            f"heuristic data {pct(s.get('passive'))}, active − passive {pts(c)} points (per seed {_per_seed(c)}).")


def queries_vs_updates(data: dict) -> str | None:
    """Do the queries add more than the update schedule alone (the no-query control)?"""
    d = data.get("differences", {}).get(_where(data), {})
    c, ci = d.get("active - control"), d.get("control - initial")
    if not c:
        return None
    verdict = ("Yes" if c["difference"] > 0 else "No, the control is better") if survives(c) else "Not shown"
    return (f"{verdict}: active − control (the same updates, heuristic grasps in place of the queries) {pts(c)} points; "
            f"the updates alone, control − initial, {pts(ci)}.")


def paper_objects(data: dict) -> str | None:
    """The paper's 8 objects: our initial, passive and active models against the paper's real-robot numbers."""
    s = data.get("success", {}).get("builtin")
    if not s:
        return None
    ours = ", ".join(f"{m} {pct(s.get(m))}" for m in ("initial", "passive", "active") if m in s)
    paper = ", ".join(f"{m} {100 * PAPER['success'][m]:.1f} %" for m in ("initial", "passive", "active"))
    three = ("initial", "passive", "active")
    same = all(m in s for m in three) and \
        sorted(three, key=lambda m: s[m]["success_rate"]) == sorted(three, key=lambda m: PAPER["success"][m])
    return (f"On the paper's 8 objects (simulated, {_plural(_seeds(data), 'seed')}): {ours}; the paper's real robot: {paper} "
            f"(40 attempts each). The three rank {'as' if same else 'otherwise than'} in the paper.")


def seed_spread(data: dict) -> str | None:
    """Where the spread over learning seeds comes from (the variance part)."""
    v = data.get("variance")
    if not v:
        return None
    total = v.get("all (learning seed)", {})
    shares = sorted(((k, x["share"]) for k, x in v.items() if k != "all (learning seed)" and x.get("share") is not None),
                    key=lambda kv: -kv[1])
    top = shares[0][1] if shares else 0.0
    verdict = "From no single source" if top < 0.5 else f"Mostly from the {shares[0][0]}"
    return (f"{verdict}: around the seed-0 passive model the learning seeds spread "
            f"{100 * total['mean']:.1f} ± {100 * (total.get('sd') or 0):.1f} points, and varied alone "
            + ", ".join(f"the {k} give{'s' if k.endswith('r') else ''} {s:.2f}" for k, s in shares)
            + " of that variance (each also holds the evaluation's own noise).")


def objects(data: dict, method: str = "active") -> str | None:
    """Which test objects the method grasps, and which it does not."""
    rates = {o: k / n for by_m in data.get("per_object", {}).values() for o, (k, n) in by_m.get(method, {}).items() if n}
    if not rates:
        return None
    good = sum(r >= 0.8 for r in rates.values())
    bad = sorted((o for o, r in rates.items() if r <= 0.2), key=lambda o: (rates[o], o))
    return (f"The {method} model grasps {good} of the {len(rates)} test objects in at least 80 % of their attempts and "
            f"{len(bad)} in at most 20 %" + (f" ({', '.join(bad[:6])}{', ...' if len(bad) > 6 else ''})" if bad else "")
            + ".")


def failures(data: dict) -> str | None:
    """Why the attempts failed: the active model's commonest reason, beside the other models'."""
    f = data.get("failures", {}).get(_where(data))
    a = (f or {}).get("active")
    if not a or not a["n"]:
        return None
    top = max(FAILURE_REASONS, key=lambda k: a["reasons"][k])
    share = {m: 100 * f[m]["reasons"][top] / f[m]["n"] for m in ("initial", "passive", "control") if m in f and f[m]["n"]}
    rest = [f"{k} {100 * a['reasons'][k] / a['n']:.1f} %" for k in FAILURE_REASONS if k != top and a["reasons"][k]]
    return (f"Mostly *{top}* ({FAILURE_REASONS[top].split(':')[0]}): {100 * a['reasons'][top] / a['n']:.1f} % of the active "
            f"model's attempts (" + ", ".join(f"{m} {v:.1f} %" for m, v in share.items()) + ")"
            + (f"; then {', '.join(rest)}" if rest else "") + ".")


QUESTIONS = (
    ("paper", "How do the paper's 8 objects compare with the paper's real robot?", paper_objects),
    ("equal_labels", "Are the queries worth more than random labels, at equal labels?", equal_labels),
    ("twice_data", "Is active learning as good as passive learning on more heuristic data?", twice_data),
    ("control", "Do the queries add more than the model's updates alone?", queries_vs_updates),
    ("spread", "Where does the seed spread come from?", seed_spread),
    ("objects", "Which objects does the learned planner grasp?", objects),
    ("failures", "Why do the grasps fail?", failures),
)
"""(key, question, answer from report.json) in the order the report asks them."""


def short_answers(data: dict) -> list[tuple[str, str, str]]:
    """(key, question, answer) for every question the run's numbers answer."""
    out = []
    for key, question, answer in QUESTIONS:
        text = answer(data)
        if text:
            out.append((key, question, text))
    return out


def answers_markdown(data: dict) -> list[str]:
    """The report's opening section: the short answers as a list."""
    found = short_answers(data)
    if not found:
        return []
    return ["## Short answers", "", *[f"- **{q}** {a}" for _, q, a in found], ""]
