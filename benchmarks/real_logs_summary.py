"""Import summary of `.a2a.npz` files (docs/real_logs.md): what imported, what was dropped or defaulted.

Usage: python benchmarks/real_logs_summary.py DIR
"""
from __future__ import annotations

import sys
from pathlib import Path

from align2act.scenario_io import load_scenario

rows = []
for p in sorted(Path(sys.argv[1]).glob("*.a2a.npz")):
    sc = load_scenario(p)
    m = sc.metadata
    sl = m.get("speed_limits", {})
    lights = m.get("traffic_lights")
    n_lights = len(sc.traffic_lights.lane_ids)
    dropped = []
    for key, text in (("dropped_tracks", "tracks"), ("dropped_map_features", "map features"),
                      ("dropped_lights", "malformed lights"), ("start_overlaps_dropped", "start-overlap agents")):
        if m.get(key):
            dropped.append(f"{len(m[key])} {text}")
    for key, text in (("one_point_lanes_skipped", "one-point lanes"), ("lights_skipped", "lights on unmapped lanes"),
                      ("num_stop_signs_unmapped", "stop signs (unmapped)")):
        if m.get(key):
            dropped.append(f"{m[key]} {text}")
    if lights and lights.get("not_imported"):
        dropped.append(f"{len(lights['not_imported'])} lights not imported")
    d = sl.get("defaulted", {})
    limits = (f"map {sl.get('from_map', 0)}, inherited {sl.get('inherited_from_connected_lanes', 0)}, "
              + ", ".join(f"default {c} {sl['defaults_m_s'][c]:.2f} m/s: {n}" for c, n in d.items()))
    if sl.get("placeholders_ignored"):
        limits += f" ({sl['placeholders_ignored']} placeholder 100 km/h ignored)"
    rows.append((sc.token, m.get("dataset", m.get("source")), f"{sc.num_iterations} it ({sc.num_iterations/10:.1f} s)",
                 len(sc.agents.ids), len(sc.map.lanes), n_lights, "yes" if m.get("expert") else "no",
                 "; ".join(dropped) or "none", limits))
print("| scenario | source | simulated | agents | lanes | light lanes | expert | dropped / not imported "
      "| speed limits (lanes) |")
print("|---|---|---|---|---|---|---|---|---|")
for r in rows:
    print("| " + " | ".join(map(str, r)) + " |")
