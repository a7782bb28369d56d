"""`learned: yes/no`: a rule no baseline passes and fresh data does.

With a fresh set (simulated data: takes re-simulated at the held-out takes' goals) every check
is against fresh data, the true floor:

- strict_success: strict success at both goals >= 0.95 x fresh data's own at the same goals;
- frechet: Frechet to the held-out takes <= 1.5 x fresh-vs-held-out at matched goals
  (frechet.floor_matched). Not also "below every baseline's": the nearest-goal lookup can come
  closer than fresh data itself, and is caught by the other checks (no diversity at fixed
  goals, little strict success), as every baseline is by at least one;
- apd: diversity at fixed goals >= 0.8 x fresh APD at the same goals;
- foot_skating: skating ratio <= max(1.5 x fresh, fresh + 0.02) (retrieve-and-shift's feet
  slide with its offset);
- precision: precision >= 0.8 x fresh data's.

Without one (real data) the rule uses the baselines and the held-out takes alone, and says so:
strict success >= 0.95 x retrieve-and-shift's (which meets the goals by construction), the
Frechet interval below every baseline's estimate, APD >= 0.5 x the k-nearest pick's (real takes at the
nearest goals, whose spread also holds their goals'), and foot skating within the same bound of
the held-out takes'. Lookup, shift and a collapsed model have no diversity at fixed goals; the
k-nearest pick misses the goals.

What was measured to choose the checks and thresholds: docs/decisions/0002-learned-verdict.md.
"""

from __future__ import annotations

SUCCESS_OF_FRESH = 0.95
FRECHET_OF_FLOOR = 1.5
APD_OF_FRESH = 0.8
APD_OF_KNN = 0.5
SKATING_FACTOR, SKATING_SLACK = 1.5, 0.02
PRECISION_OF_FRESH = 0.8


def _skating_ok(value: float, reference: float) -> bool:
    return value <= max(SKATING_FACTOR * reference, reference + SKATING_SLACK)


def verdict(model: dict, baselines: dict, fresh: dict | None, floor_matched: float | None,
            held_out_skating: float) -> dict:
    """{"verdict", "checks", "reference", "rule"}: `model`, each baseline and `fresh` are flat
    measure dicts (evaluate.measure_set); every check must hold."""
    f = model["frechet"]
    below_baselines = all(f["high"] < b["frechet"]["value"] for b in baselines.values())
    if fresh is not None:
        checks = {
            "strict_success": model["success_10cm_strict"]["both"]
                              >= SUCCESS_OF_FRESH * fresh["success_10cm_strict"]["both"],
            "frechet": f["value"] <= FRECHET_OF_FLOOR * floor_matched,
            "apd": model["apd"] >= APD_OF_FRESH * fresh["apd"],
            "foot_skating": _skating_ok(model["foot_skating_ratio"], fresh["foot_skating_ratio"]),
            "precision": model["precision"] >= PRECISION_OF_FRESH * fresh["precision"],
        }
        reference, rule = "fresh", "against fresh simulated takes at the same goals"
    else:
        checks = {
            "strict_success": model["success_10cm_strict"]["both"]
                              >= SUCCESS_OF_FRESH * baselines["shift"]["success_10cm_strict"]["both"],
            "frechet": below_baselines,
            "apd": model["apd"] >= APD_OF_KNN * baselines["knn"]["apd"],
            "foot_skating": _skating_ok(model["foot_skating_ratio"], held_out_skating),
        }
        reference, rule = "baselines", "no fresh data (real takes): against the baselines and held-out takes alone"
    return {"verdict": bool(all(checks.values())), "checks": {k: bool(v) for k, v in checks.items()},
            "reference": reference, "rule": rule}


__all__ = ["verdict", "SUCCESS_OF_FRESH", "FRECHET_OF_FLOOR", "APD_OF_FRESH", "APD_OF_KNN",
           "SKATING_FACTOR", "SKATING_SLACK", "PRECISION_OF_FRESH"]
