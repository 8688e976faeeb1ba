"""Pictures of scenarios and simulations (matplotlib, Agg): map, lanes, lights by state, crosswalks,
agents as oriented boxes with ids, the ego and its logged / driven path, plans at chosen steps, the goal
region where the scenario has one (CommonRoad). A scenario without a logged expert shows no "logged ego"."""

from __future__ import annotations

from pathlib import Path as FsPath

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

from .atomic import atomic_output  # noqa: E402
from .frames import box_corners, rear_axle_to_center  # noqa: E402
from .scenario import Scenario  # noqa: E402
from .types import AgentType, LightState  # noqa: E402

LIGHT_COLOURS = {LightState.GREEN: "#2ca02c", LightState.YELLOW: "#ffbf00", LightState.RED: "#d62728",
                 LightState.UNKNOWN: "#7f7f7f"}
AGENT_COLOURS = {AgentType.VEHICLE: "#1f77b4", AgentType.PEDESTRIAN: "#ff7f0e", AgentType.BICYCLE: "#9467bd",
                 AgentType.STATIC_OBJECT: "#8c564b"}


def _draw_map(ax, scenario: Scenario, frame: int) -> None:
    m = scenario.map
    for poly in m.drivable_area:
        ax.add_patch(MplPolygon(poly, closed=True, fc="#e8e8e8", ec="none", zorder=0))
    for area in m.areas:
        if area.kind == "crosswalk":
            ax.add_patch(MplPolygon(area.polygon, closed=True, fc="none", ec="#555555", hatch="////", lw=0.6, zorder=1))
        elif area.kind == "pickup_dropoff":
            ax.add_patch(MplPolygon(area.polygon, closed=True, fc="#cfe8ff", ec="#3b7dd8", lw=0.8, zorder=1))
    for lane in m.lanes.values():
        ls = ":" if lane.is_intersection else "--"
        ax.plot(*lane.centerline.T, ls, color="#aaaaaa", lw=0.5, zorder=2)
        if not lane.is_intersection:
            for bound, btype in ((lane.left_boundary, lane.left_boundary_type),
                                 (lane.right_boundary, lane.right_boundary_type)):
                marked = int(btype) >= 2
                ax.plot(*bound.T, "-", color="#444444" if marked else "#bbbbbb", lw=0.8 if marked else 0.5, zorder=2)
    lights = scenario.traffic_lights.at(frame) if scenario.traffic_lights.lane_ids.size else None
    for sl in m.stop_lines:
        colour = "#444444"
        if lights is not None:
            states = [lights.state_of(i) for i in sl.lane_ids]
            states = [s for s in states if s is not None]
            if states:
                colour = LIGHT_COLOURS[states[0]]
        ax.plot(*sl.line.T, "-", color=colour, lw=3, zorder=3)


def _has_expert(scenario: Scenario) -> bool:
    """Whether the scenario logs the ego over its simulated frames (CommonRoad planning problems do not)."""
    return scenario.logs_expert()


def _draw_goal(ax, scenario: Scenario) -> list[np.ndarray]:
    """The goal region's polygons (metadata['goal']['polygons']), drawn; returns them for framing the view."""
    goal = scenario.metadata.get("goal") if isinstance(scenario.metadata, dict) else None
    out = []
    for poly in (goal or {}).get("polygons") or []:
        pts = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
        if len(pts) < 3 or not np.all(np.isfinite(pts)):
            continue
        ax.add_patch(MplPolygon(pts, closed=True, fc="#2ca02c", ec="#1a6b1a", alpha=0.25, lw=1.0, zorder=3,
                                label="goal region" if not out else None))
        out.append(pts)
    return out


def _draw_agents(ax, ids, types, sizes, states, valid, label: bool = True) -> None:
    for i in np.nonzero(valid)[0]:
        corners = box_corners(states[i, :3], sizes[i, 0], sizes[i, 1])
        colour = AGENT_COLOURS[AgentType(int(types[i]))]
        ax.add_patch(MplPolygon(corners, closed=True, fc=colour, ec="k", lw=0.5, alpha=0.8, zorder=5))
        x, y, h = states[i, :3]
        ax.plot([x, x + 0.5 * sizes[i, 0] * np.cos(h)], [y, y + 0.5 * sizes[i, 0] * np.sin(h)], "k-", lw=0.5, zorder=6)
        small = sizes[i, 0] < 1.5  # pedestrians, cones: a marker so they are visible, the id beside it
        if small:
            ax.plot([x], [y], "o", ms=3.5, color=colour, mec="k", mew=0.4, zorder=6)
        if label:
            ax.text(x + (0.8 if small else 0.0), y + (0.8 if small else 0.0), str(int(ids[i])), fontsize=6,
                    ha="left" if small else "center", va="bottom" if small else "center", zorder=7, clip_on=True)


def _draw_ego(ax, scenario: Scenario, state: np.ndarray, colour: str = "#e377c2") -> None:
    v = scenario.vehicle
    centre = rear_axle_to_center(state[:3], v.rear_axle_to_center)
    ax.add_patch(MplPolygon(box_corners(centre, v.length, v.width), closed=True, fc=colour, ec="k", lw=0.8, zorder=8))
    ax.text(centre[0], centre[1], "ego", fontsize=6, ha="center", va="center", zorder=9, clip_on=True)


def _frame_view(ax, centre: np.ndarray, radius: float) -> None:
    ax.set_xlim(centre[0] - radius, centre[0] + radius)
    ax.set_ylim(centre[1] - radius, centre[1] + radius)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)


def render_scenario(scenario: Scenario, frame: int | None = None, path: str | FsPath = "scene.png",
                    radius: float = 60.0, dpi: int = 150) -> FsPath:
    """One frame of a scenario (default: the first simulated frame) with the logged ego path."""
    frame = scenario.start_index if frame is None else int(frame)
    if not 0 <= frame < scenario.num_frames:
        raise ValueError(f"frame: {frame} outside 0..{scenario.num_frames - 1}")
    fig, ax = plt.subplots(figsize=(6, 6))
    _draw_map(ax, scenario, frame)
    ego = scenario.ego_states
    goal = _draw_goal(ax, scenario)
    if _has_expert(scenario):
        logged = ego[scenario.start_index: scenario.end_index + 1, :2]
        ax.plot(logged[:, 0], logged[:, 1], "-", color="#e377c2", lw=1.2, zorder=4, label="logged ego")
    else:  # no log to show: frame the start and the goal region
        logged = np.concatenate([ego[scenario.start_index: scenario.start_index + 1, :2], *goal])
    a = scenario.agents
    _draw_agents(ax, a.ids, a.types, a.sizes, a.states[frame], a.valid[frame])
    _draw_ego(ax, scenario, ego[frame])
    # centre the view on the logged path over the window, so the whole manoeuvre is in the picture
    lo, hi = logged.min(axis=0), logged.max(axis=0)
    _frame_view(ax, 0.5 * (lo + hi), max(radius * 0.6, 0.5 * float(np.max(hi - lo)) + 15.0))
    t = (frame - scenario.start_index) * scenario.dt
    ax.set_title(f"{scenario.token}  [{scenario.scenario_type}]  t={t:+.1f} s", fontsize=7)
    return _save(fig, ax, path, dpi)


def _save(fig, ax, path: str | FsPath, dpi: int) -> FsPath:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=6, loc="upper right")
    out = FsPath(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(out) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return out


def render_simulation(scenario: Scenario, history, path: str | FsPath, steps: list[int] | None = None,
                      radius: float = 60.0, dpi: int = 150) -> FsPath:
    """A simulation's last frame: map, agents as simulated, the logged and the driven ego path, and the
    plans at `steps` (default: every 3 s)."""
    last = history.num_iterations - 1
    frame = scenario.start_index + last
    fig, ax = plt.subplots(figsize=(6, 6))
    _draw_map(ax, scenario, min(frame, scenario.num_frames - 1))
    _draw_goal(ax, scenario)
    if _has_expert(scenario):
        exp = scenario.expert_states()
        ax.plot(exp[:, 0], exp[:, 1], "--", color="#888888", lw=1.0, zorder=4, label="logged ego")
    ax.plot(history.ego_states[:, 0], history.ego_states[:, 1], "-", color="#e377c2", lw=1.4, zorder=4,
            label="driven ego")
    steps = list(range(0, last, 30)) if steps is None else steps
    for k in steps:
        if 0 <= k < len(history.plans) and history.plans[k] is not None:
            poses = history.plans[k].poses
            ax.plot(poses[:, 0], poses[:, 1], "-", color="#17becf", lw=0.8, alpha=0.8, zorder=4)
    _draw_agents(ax, history.agent_ids, history.agent_types, history.agent_sizes, history.agent_states[last],
                 history.agent_valid[last])
    _draw_ego(ax, scenario, history.ego_states[last])
    _frame_view(ax, history.ego_states[last, :2], radius)
    ax.set_title(f"{scenario.token}  {history.planner_name} ({history.mode})", fontsize=7)
    return _save(fig, ax, path, dpi)


def render_gif(scenario: Scenario, path: str | FsPath, every: int = 5, radius: float = 50.0, dpi: int = 80) -> FsPath:
    """The whole log as an animated GIF (every `every`-th frame, pillow writer)."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig, ax = plt.subplots(figsize=(5, 5))
    frames = list(range(0, scenario.num_frames, every))

    def draw(frame: int):
        ax.clear()
        _draw_map(ax, scenario, frame)
        _draw_goal(ax, scenario)
        a = scenario.agents
        _draw_agents(ax, a.ids, a.types, a.sizes, a.states[frame], a.valid[frame])
        _draw_ego(ax, scenario, scenario.ego_states[frame])
        _frame_view(ax, scenario.ego_states[frame, :2], radius)
        ax.set_title(f"{scenario.token} t={(frame - scenario.start_index) * scenario.dt:+.1f} s", fontsize=7)
        return []

    anim = FuncAnimation(fig, draw, frames=frames)
    out = FsPath(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(out) as tmp:
        anim.save(tmp, writer=PillowWriter(fps=max(1, int(round(1.0 / (scenario.dt * every))))), dpi=dpi)
    plt.close(fig)
    return out
