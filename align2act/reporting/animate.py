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


def _view(frames: list[dict], radius: float) -> tuple[np.ndarray, float]:
    """A fixed square view over the whole drive (the map is then drawn once): its centre and half-width."""
    xy = np.array([f["ego"][:2] for f in frames])
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    return 0.5 * (lo + hi), max(radius, 0.5 * float(np.max(hi - lo)) + 0.5 * radius)


def animate(scenario, trace: dict, path: str | Path, radius: float = 30.0, dpi: int = 80,
            title: str = "") -> Path:
    """Write the GIF of `trace` (align2act.reporting.jobstats.build_trace) over `scenario`'s map.

    The map, legend and axes are drawn once; each frame restores them and draws only what moves (matplotlib's
    blitting), which keeps a 50-frame animation to seconds."""
    from PIL import Image

    frames = trace["frames"]
    if not frames:
        raise ValueError(f"trace of {title or scenario.token}: no frames to animate")
    fig, ax = plt.subplots(figsize=(6.0, 6.0), dpi=dpi)
    _draw_map(ax, scenario, scenario.start_index)
    centre, half = _view(frames, radius)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)
    ids, types, sizes = trace["agent_ids"], trace["agent_types"], trace["agent_sizes"]
    v = scenario.vehicle
    calls = trace.get("calls") or []
    ego_path = np.array([f["ego"][:2] for f in frames])
    handles = [Line2D([], [], color=c, lw=4.0 if k == "plan" else 1.6, alpha=0.45 if k == "plan" else 1.0,
                      ls="--" if k == "proposal" else "-", label=PLAN_LABELS[k]) for k, c in PLAN_COLOURS.items()]
    handles += [Line2D([], [], color=CLAIMED, lw=2.0, label="hazard named by the LLM"),
                Line2D([], [], color=MISSED, lw=2.0, label="hazard the LLM missed")]
    ax.legend(handles=handles, fontsize=5.5, loc="upper left", framealpha=0.85)
    fig.tight_layout()
    title_artist = fig.suptitle(" ", fontsize=7, y=0.995)
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)
    images = []
    for f in frames:
        fig.canvas.restore_region(background)
        artists: list = []
        for sl in scenario.map.stop_lines:  # over the map's own stop lines, in this frame's light state
            artists += ax.plot(*sl.line.T, "-", color=_light_colour(trace, f, sl.lane_ids), lw=3.5, zorder=3.5)
        claimed, actual = _hazards_at(calls, f["i"])
        for k, x, y, h in f["agents"]:
            aid = ids[k]
            edge, lw = ("k", 0.5)
            if aid in claimed:
                edge, lw = CLAIMED, 2.0
            elif aid in actual:
                edge, lw = MISSED, 2.0
            artists.append(ax.add_patch(MplPolygon(box_corners(np.array([x, y, h]), sizes[k][0], sizes[k][1]),
                                                   closed=True, fc=AGENT_COLOURS[AgentType(int(types[k]))], ec=edge,
                                                   lw=lw, alpha=0.8, zorder=5)))
        n = len(images)
        artists += ax.plot(ego_path[: n + 1, 0], ego_path[: n + 1, 1], "-", color="#e377c2", lw=1.0, zorder=4)
        # the executed plan wide and light underneath, so the proposal and the shield's output stay visible
        # where they coincide with it
        for key, lw, alpha, z in (("plan", 4.0, 0.45, 6), ("shielded", 1.6, 1.0, 7), ("proposal", 1.2, 1.0, 8)):
            pts = f.get(key)
            if pts:
                a = np.asarray(pts)
                artists += ax.plot(a[:, 0], a[:, 1], "--" if key == "proposal" else "-", color=PLAN_COLOURS[key],
                                   lw=lw, alpha=alpha, zorder=z, solid_capstyle="round")
        centre_pose = rear_axle_to_center(np.asarray(f["ego"][:3]), v.rear_axle_to_center)
        artists.append(ax.add_patch(MplPolygon(box_corners(centre_pose, v.length, v.width), closed=True,
                                               fc="#e377c2", ec="k", lw=0.8, zorder=9)))
        what = f.get("selected") or f.get("source") or ""
        level = f.get("level")
        title_artist.set_text(f"{title}  t={f['t']:.1f} s  v={f['ego'][3]:.1f} m/s  {what}"
                              + (f"  shield: {level}" if level else ""))
        for artist in sorted(artists, key=lambda a: a.get_zorder()):
            ax.draw_artist(artist)
        fig.draw_artist(title_artist)
        fig.canvas.blit(fig.bbox)
        images.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()))
        for artist in artists:
            artist.remove()
    plt.close(fig)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    duration_ms = int(round(100 * trace.get("every", 1)))  # real time: a trace frame is `every` steps of 0.1 s
    # one palette for the whole animation, from a few frames side by side (quantizing each frame on its own
    # is most of the time of writing a GIF)
    picks = [images[k] for k in sorted({0, len(images) // 3, 2 * len(images) // 3, len(images) - 1})]
    mosaic = Image.new("RGB", (picks[0].width * len(picks), picks[0].height))
    for k, im in enumerate(picks):
        mosaic.paste(im, (k * im.width, 0))
    palette = mosaic.quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    frames_p = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    with atomic_output(out) as tmp:
        frames_p[0].save(tmp, format="GIF", save_all=True, append_images=frames_p[1:], duration=duration_ms, loop=0)
    return out
