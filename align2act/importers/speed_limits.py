"""Speed limits of imported lanes: the map's own where it is real, else a documented default per road class.

Order, per lane: (1) the limit the file gives, unless it is a known placeholder; (2) the largest limit of
its predecessors/successors (connectors often carry none), a few rounds deep; (3) the default of its road
class below. Which of the three each lane got is counted in the scenario's metadata (`speed_limits`).

Defaults (m/s), chosen as the common statutory limit of the class:
- motorway 29.06 (65 mph, the usual US interstate limit); in Germany (`DEU`) 36.11 (the 130 km/h advisory
  speed of the Autobahn, as the highD recordings' own signs give);
- rural 24.59 (55 mph; 88 km/h);
- urban 13.41 (30 mph, about 50 km/h); the nuScenes cities: Boston 11.18 (25 mph, the city's default since
  2017), Singapore 13.89 (50 km/h, the national default).

Known placeholders: ScenarioNet's nuScenes files give 100 km/h on every lane polygon (the nuScenes map
has no speed-limit layer), which is no limit on city streets; those values are ignored.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from ..map import Lane
from .common import propagate_speed_limits

ROAD_CLASSES = ("motorway", "rural", "urban")
DEFAULT_LIMITS = {"motorway": 29.06, "rural": 24.59, "urban": 13.41}  # m/s
REGION_LIMITS = {("motorway", "deu"): 36.11, ("urban", "boston"): 11.18, ("urban", "singapore"): 13.89}
PLACEHOLDER_LIMITS = {"nuscenes": (100.0 / 3.6,)}  # m/s values a dataset writes where it knows no limit


def default_limit(road_class: str, region: str = "") -> float:
    """The default limit (m/s) of a road class; `region` (a country code or city, lower case) may refine it."""
    region = region.lower()
    for (cls, key), value in REGION_LIMITS.items():
        if cls == road_class and key and key in region:
            return value
    return DEFAULT_LIMITS[road_class]


def is_placeholder(value: float, dataset: str) -> bool:
    return any(abs(value - p) < 1e-3 for p in PLACEHOLDER_LIMITS.get(dataset.lower(), ()))


def assign_speed_limits(lanes: dict[int, Lane], file_limits: dict[int, float], road_class: dict[int, str],
                        dataset: str = "", region: str = "") -> dict:
    """Set every lane's `speed_limit` in place (see the module doc) and return the JSON-able record.

    `file_limits`: lane id -> the limit the file gives (m/s; lanes without one absent);
    `road_class`: lane id -> one of ROAD_CLASSES (missing: urban)."""
    placeholders = 0
    for lane in lanes.values():
        v = file_limits.get(lane.id, float("nan"))
        if np.isfinite(v) and v > 0 and is_placeholder(v, dataset):
            placeholders += 1
            v = float("nan")
        lane.speed_limit = float(v) if np.isfinite(v) and v > 0 else float("nan")
    from_file = sum(1 for ln in lanes.values() if not np.isnan(ln.speed_limit))
    propagate_speed_limits(lanes)
    inherited = sum(1 for ln in lanes.values() if not np.isnan(ln.speed_limit)) - from_file
    defaulted: Counter = Counter()
    for lane in lanes.values():
        if np.isnan(lane.speed_limit):
            cls = road_class.get(lane.id, "urban")
            lane.speed_limit = default_limit(cls, region)
            defaulted[cls] += 1
    classes = Counter(road_class.get(i, "urban") for i in lanes)
    main_class = classes.most_common(1)[0][0] if classes else "urban"
    info = {"from_map": from_file, "inherited_from_connected_lanes": inherited,
            "defaulted": dict(sorted(defaulted.items())), "placeholders_ignored": placeholders,
            "road_classes": dict(sorted(classes.items())),
            "defaults_m_s": {c: default_limit(c, region) for c in sorted(set(defaulted) | {main_class})},
            "map_default_m_s": default_limit(main_class, region)}
    if placeholders:
        info["placeholder_note"] = (f"{placeholders} lanes gave "
                                    f"{PLACEHOLDER_LIMITS[dataset.lower()][0] * 3.6:.0f} km/h, "
                                    f"a placeholder of {dataset} files, not a limit")
    return info


def warn_text(where: str, info: dict) -> str | None:
    """One line for stderr when defaults or placeholders were used, else None."""
    if not info["defaulted"] and not info["placeholders_ignored"]:
        return None
    parts = [f"{n} lanes defaulted to the {c} limit {info['defaults_m_s'][c]:.2f} m/s"
             for c, n in info["defaulted"].items()]
    if info["placeholders_ignored"]:
        parts.insert(0, info["placeholder_note"])
    return f"{where}: speed limits: " + "; ".join(parts)
