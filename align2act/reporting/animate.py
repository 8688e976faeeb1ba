"""A job's trace as an animated GIF: the map (drawn once), stop lines coloured by their light's state, agents
as boxes (hazards of the last LLM call highlighted), the ego, its driven path, and the plans of the step:
the LLM's proposal, the shield's output and the executed plan in distinct colours."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

from ..atomic import atomic_output  # noqa: E402
from ..frames import box_corners, rear_axle_to_center  # noqa: E402
from ..render import AGENT_COLOURS, LIGHT_COLOURS, _draw_map  # noqa: E402
from ..types import AgentType, LightState  # noqa: E402

PLAN_COLOURS = {"proposal": "#1f77b4", "shielded": "#ff7f0e", "plan": "#2ca02c"}
PLAN_LABELS = {"proposal": "LLM proposal", "shielded": "after the shield", "plan": "executed (after MPC / selection)"}
CLAIMED = "#d62728"  # hazard the chain names (and the shield's check confirms)
MISSED = "#9400d3"  # hazard the shield's check finds that the chain does not name
PHANTOM_NOTE = "phantom hazards (named, not found) are listed beside the animation"


def _hazards_at(calls: list[dict], iteration: int) -> tuple[set[int], set[int]]:
    """(claimed, actual) agent ids of the last LLM call at or before `iteration`."""
    last = None
    for c in calls:
        if c["iteration"] <= iteration:
            last = c
    ver = (last or {}).get("verification") or {}
    return set(ver.get("hazards_claimed") or []), set(ver.get("hazards_actual") or [])


def _light_colour(trace: dict, frame: dict, lane_ids) -> str:
    col = {lane: j for j, lane in enumerate(trace["light_lane_ids"])}
    states = [frame["lights"][col[i]] for i in lane_ids if i in col and col[i] < len(frame["lights"])]
    return LIGHT_COLOURS[LightState(states[0])] if states else "#444444"


def animate(scenario, trace: dict, path: str | Path, radius: float = 45.0, dpi: int = 72,
            title: str = "") -> Path:
    """Write the GIF of `trace` (align2act.reporting.jobstats.build_trace) over `scenario`'s map."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    frames = trace["frames"]
    if not frames:
        raise ValueError(f"trace of {title or scenario.token}: no frames to animate")
    fig, ax = plt.subplots(figsize=(5.6, 5.6))
    _draw_map(ax, scenario, scenario.start_index)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)
    ids, types, sizes = trace["agent_ids"], trace["agent_types"], trace["agent_sizes"]
    v = scenario.vehicle
    calls = trace.get("calls") or []
    ego_path = np.array([f["ego"][:2] for f in frames])
    handles = [Line2D([], [], color=c, lw=1.6, ls="--" if k == "proposal" else "-", label=PLAN_LABELS[k])
               for k, c in PLAN_COLOURS.items()]
    handles += [Line2D([], [], color=CLAIMED, lw=2.0, label="hazard named by the LLM"),
                Line2D([], [], color=MISSED, lw=2.0, label="hazard the LLM missed")]
    ax.legend(handles=handles, fontsize=5.5, loc="upper left", framealpha=0.85)
    dynamic: list = []

    def draw(n: int):
        for artist in dynamic:
            artist.remove()
        dynamic.clear()
        f = frames[n]
        for sl in scenario.map.stop_lines:  # over the map's own stop lines, in this frame's light state
            dynamic += ax.plot(*sl.line.T, "-", color=_light_colour(trace, f, sl.lane_ids), lw=3.5, zorder=3.5)
        claimed, actual = _hazards_at(calls, f["i"])
        for k, x, y, h in f["agents"]:
            aid = ids[k]
            colour = AGENT_COLOURS[AgentType(int(types[k]))]
            edge, lw = ("k", 0.5)
            if aid in claimed:
                edge, lw = CLAIMED, 2.0
            elif aid in actual:
                edge, lw = MISSED, 2.0
            patch = MplPolygon(box_corners(np.array([x, y, h]), sizes[k][0], sizes[k][1]), closed=True, fc=colour,
                               ec=edge, lw=lw, alpha=0.8, zorder=5)
            ax.add_patch(patch)
            dynamic.append(patch)
        dynamic += ax.plot(ego_path[: n + 1, 0], ego_path[: n + 1, 1], "-", color="#e377c2", lw=1.0, zorder=4)
        for key in ("proposal", "shielded", "plan"):
            pts = f.get(key)
            if pts:
                a = np.asarray(pts)
                dynamic += ax.plot(a[:, 0], a[:, 1], "--" if key == "proposal" else "-", color=PLAN_COLOURS[key],
                                   lw=1.4 if key == "plan" else 1.1, zorder=6 + ("proposal", "shielded",
                                                                                 "plan").index(key))
        ego = np.asarray(f["ego"][:3])
        centre = rear_axle_to_center(ego, v.rear_axle_to_center)
        patch = MplPolygon(box_corners(centre, v.length, v.width), closed=True, fc="#e377c2", ec="k", lw=0.8,
                           zorder=9)
        ax.add_patch(patch)
        dynamic.append(patch)
        ax.set_xlim(ego[0] - radius, ego[0] + radius)
        ax.set_ylim(ego[1] - radius, ego[1] + radius)
        what = f.get("selected") or f.get("source") or ""
        level = f.get("level")
        ax.set_title(f"{title}  t={f['t']:.1f} s  v={f['ego'][3]:.1f} m/s  {what}"
                     + (f"  shield: {level}" if level else ""), fontsize=7)
        return []

    anim = FuncAnimation(fig, draw, frames=len(frames))
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    dt = 0.1 * trace.get("every", 1)
    with atomic_output(out) as tmp:
        anim.save(tmp, writer=PillowWriter(fps=max(1, int(round(1.0 / dt)))), dpi=dpi)
    plt.close(fig)
    return out
