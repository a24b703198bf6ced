"""Write the README's table of benchmark figures from ``benchmarks/results/*.json`` (between the
``<!-- bench:begin -->`` and ``<!-- bench:end -->`` markers), so that the README never holds a figure
by hand.

    python benchmarks/readme_table.py [--readme README.md] [--results benchmarks/results]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"


def _get(d: dict, path: str):
    for k in path.split("."):
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _fmt(v, unit: str = "", scale: float = 1.0, digits: int = 1) -> str:
    if v is None:
        return "-"
    return f"{v * scale:.{digits}f}{unit}"


# (figure, script, [(json path, unit, scale, digits)], target)
ROWS = [
    ("grasp trials / s on one core, built-in / YCB", "bench_sim",
     [("builtin.trials_per_s_per_core", "", 1, 1), ("ycb.trials_per_s_per_core", "", 1, 1)], "≥ 4"),
    ("share of trial time inside `mj_step`, built-in / YCB", "bench_sim",
     [("builtin.physics_share_of_trial_time", " %", 100, 1), ("ycb.physics_share_of_trial_time", " %", 100, 1)], "≥ 90 %"),
    ("perception per scene: ray-cast capture / perceive", "bench_sim",
     [("perception.capture_s", " s", 1, 3), ("perception.perceive_s", " s", 1, 3)], ""),
    ("`collect`, 2 workers over 1: pool alive (warm) / start-up included (cold)", "bench_sim",
     [("workers.speedup_2_over_1", "×", 1, 2), ("workers.speedup_2_over_1_cold", "×", 1, 2)], "≥ 1.85× (warm)"),
    ("MAP planning of one grasp (`plan_one`: features + 16 starts × 40 iterations), median on one thread / p90",
     "bench_plan", [("plan_time_median_one_thread_s", " ms", 1000, 0), ("plan_time_p90_one_thread_s", " ms", 1000, 0)], "< 50 ms"),
    ("MAP planning with torch's default threads in the caller, median / p90", "bench_plan",
     [("plan_time_median_s", " ms", 1000, 0), ("plan_time_p90_s", " ms", 1000, 0)], ""),
    ("MAP planning on one thread (features precomputed), median: one network / 5-member ensemble, mean / lower bound", "bench_plan",
     [("map_median_one_thread_by_model_s.k1_map", " ms", 1000, 0), ("map_median_one_thread_by_model_s.k5_mean", " ms", 1000, 0),
      ("map_median_one_thread_by_model_s.k5_lcb1", " ms", 1000, 0)], "K = 5 < 2× K = 1 and < 80 ms"),
    ("the same with autograd's gradient in the optimiser's loop (as before): times the NumPy loop's, one network / ensemble lower bound",
     "bench_plan", [("map_one_thread_by_gradient.k1_map.autograd_over_numpy", "×", 1, 2),
                    ("map_one_thread_by_gradient.k5_lcb1.autograd_over_numpy", "×", 1, 2)], ""),
    ("active query, median: max success / max uncertainty / explore", "bench_active",
     [("query_time_s.max_success.median", " ms", 1000, 0), ("query_time_s.max_uncertainty.median", " ms", 1000, 0),
      ("query_time_s.explore.median", " ms", 1000, 1)], "< 100 ms (paper 8.11 / 4.15 / 2.53 s)"),
    ("active update: per round (16 queries) / full on 10,000 grasps", "bench_active",
     [("round_update_16_grasps_s", " s", 1, 3), ("full_update_10000_grasps_s", " s", 1, 2)], "< 0.5 s / < 5 s"),
    ("ensemble recipe, 5 members: BALD / Thompson query, median", "bench_active",
     [("query_time_s.bald_ensemble.median", " ms", 1000, 0), ("query_time_s.thompson_ensemble.median", " ms", 1000, 0)], ""),
    ("ensemble recipe update: per round (16 + 64 replayed) / full on 10,000 grasps (30 epochs)", "bench_active",
     [("ensemble_round_update_16_plus_64_grasps_s", " s", 1, 3), ("ensemble_full_update_10000_grasps_30_epochs_s", " s", 1, 1)], ""),
    ("autoencoder step, batch of 64: channels-last output conv / default layout", "bench_train",
     [("autoencoder_step_batch_64_s", " s", 1, 2), ("autoencoder_step_batch_64_default_layout_s", " s", 1, 2)], ""),
    ("voxel encoder per scene / heads, one epoch on 10,000 grasps", "bench_train",
     [("encoder_time_per_scene_s", " ms", 1000, 1), ("heads_epoch_10000_grasps_s", " s", 1, 2)], ""),
    ("`collect` trials / s, local pool, 1 / 2 workers (warm)", "bench_backends",
     [("backends.local.1.trials_per_s_warm", "", 1, 1), ("backends.local.2.trials_per_s_warm", "", 1, 1)], ""),
    ("`collect` trials / s, Ray actors, 1 / 2 workers (warm)", "bench_backends",
     [("backends.ray.1.trials_per_s_warm", "", 1, 1), ("backends.ray.2.trials_per_s_warm", "", 1, 1)], ""),
    ("label trust: agreement on repeat / with the timestep halved", "label_trust",
     [("repeat.agreement", " %", 100, 1), ("half_dt.agreement", " %", 100, 1)], "100 % / ≥ 90 %"),
    ("label trust: successes that survive the shake / 2g hold tests", "label_trust",
     [("shake.successes_kept", " %", 100, 1), ("2g.successes_kept", " %", 100, 1)], ""),
    ("Ray's time over the local pool's at 2 workers: warm / cold", "bench_backends",
     [("ray_over_local_time_2_workers_warm", "×", 1, 3), ("ray_over_local_time_2_workers_cold", "×", 1, 3)], "≤ 1.10× (warm)"),
]


def table(results: Path) -> str:
    data = {p.stem: json.loads(p.read_text()) for p in sorted([*results.glob("bench_*.json"), results / "label_trust.json"])
            if p.is_file()}
    lines = ["| figure | measured | target | script |", "|---|---|---|---|"]
    for figure, script, cells, target in ROWS:
        d = data.get(script)
        if d is None:
            continue
        lines.append(f"| {figure} | {' / '.join(_fmt(_get(d, p), u, s, n) for p, u, s, n in cells)} | {target} | `{script}` |")
    lines.append("")
    for script, d in data.items():
        m = d.get("machine", {})
        if m:  # (records before provenance.machine: cpu a string, cpu_count, versions at the top)
            cpu = m.get("cpu", "?")
            if isinstance(cpu, dict):  # the family/model tells two CPUs of one name apart (their last bits differ)
                cpu = cpu.get("model", "?") + (f" ({cpu['family_model']})" if cpu.get("family_model") else "")
            v = {**m, **(m.get("versions") or {})}
            lines.append(f"- `{script}`: {cpu}, {m.get('cpu_count', m.get('logical_cpus', '?'))} cores"
                         f"{', GPU ' + m['gpu'] if m.get('gpu') else ', no GPU'}, MuJoCo {v.get('mujoco', '?')}, "
                         f"torch {v.get('torch', '?')}{', Ray ' + m['ray'] if m.get('ray') else ''}; "
                         f"measured {m.get('measured_at', '?')}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--readme", default="README.md")
    ap.add_argument("--results", default="benchmarks/results")
    args = ap.parse_args()
    readme = Path(args.readme)
    text = readme.read_text()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{readme} has no {BEGIN} ... {END} block")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(f"{head}{BEGIN}\n{table(Path(args.results))}\n{END}{tail}")
    print(f"wrote the benchmark table of {readme}")


if __name__ == "__main__":
    main()
