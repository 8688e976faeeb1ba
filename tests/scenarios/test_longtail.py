"""The long-tail split `builtin-longtail`: each type's defining situation on every seed of the split, what the
expert does about it, the split's ids, and log replay (slow)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from align2act.frames import box_corners, rear_axle_to_center
from align2act.scenarios.checks import check_scenario
from align2act.scenarios.generator import Draft, generate, type_index
from align2act.scenarios.kinds import BUILDERS
from align2act.scenarios.kinds.longtail import LONGTAIL_TYPES
from align2act.scenarios.paths import ArcPath
from align2act.scenarios.registry import TEST14_SEEDS, get_scenario, list_scenarios
from align2act.types import AgentType, EgoIndex, LightState

SIM = slice(20, 170)
FRONT = 3.915


@pytest.fixture(scope="module")
def split():
    """Every scenario of the split, by type."""
    return {t: [generate(t, s) for s in TEST14_SEEDS] for t in LONGTAIL_TYPES}


def _speed(s):
    return s.ego_states[:, EgoIndex.VELOCITY_X]


def _lane_poly(s, lane_id):
    lane = s.map.lanes[lane_id]
    return shapely.Polygon(np.concatenate([lane.left_boundary, lane.right_boundary[::-1]]))


def _width(lane):
    return float(np.linalg.norm(lane.left_boundary[0] - lane.right_boundary[0]))


def _agent(s, agent_id):
    return int(np.nonzero(s.agents.ids == agent_id)[0][0])


def _box(s, k, j):
    st = s.agents.states[k, j]
    return shapely.Polygon(box_corners(st[:3], s.agents.sizes[j, 0], s.agents.sizes[j, 1]))


def _ego_box(s, k):
    v = s.vehicle
    c = rear_axle_to_center(s.ego_states[k, :3], v.rear_axle_to_center)
    return shapely.Polygon(box_corners(c, v.length, v.width))


def _ego_corners(s, frames):
    v = s.vehicle
    c = rear_axle_to_center(s.ego_states[frames, :3], v.rear_axle_to_center)
    return box_corners(c, v.length, v.width)  # (K, 4, 2)


def _stationary(s):
    sp = np.hypot(s.agents.states[..., 3], s.agents.states[..., 4])
    return np.array([bool(np.all(s.agents.valid[:, j]) and np.nanmax(sp[:, j]) < 1e-6)
                     for j in range(len(s.agents.ids))])


def _route_offsets(s, frames=slice(None)):
    """Arc length and lateral offset (left +) of the expert's rear axle on the route the planner is given."""
    return ArcPath(s.route.centerline).project(s.ego_states[frames, :2])


def test_split_is_listed_fixed_and_disjoint_from_training():
    ids = list_scenarios("builtin-longtail")
    assert len(ids) == 10 * len(LONGTAIL_TYPES) and len(LONGTAIL_TYPES) >= 9
    assert {i.split("/")[1] for i in ids} == set(LONGTAIL_TYPES)
    train = list_scenarios("builtin-longtail-train", n=50)
    assert len(train) == 50 and not set(ids) & set(train)
    assert not set(ids) & set(list_scenarios("builtin-test14"))
    # the long-tail random streams never meet the Test14 types'
    assert min(type_index(t) for t in LONGTAIL_TYPES) >= 1000
    assert get_scenario(ids[0]).scenario_type == LONGTAIL_TYPES[0]


def test_cli_lists_the_split(capsys):
    import argparse
    import json

    from align2act.commands import scenarios as cmd
    parser = argparse.ArgumentParser()
    cmd.register(parser.add_subparsers())
    args = parser.parse_args(["scenarios", "list", "--split", "builtin-longtail", "--json"])
    assert args.func(args) == 0
    assert json.loads(capsys.readouterr().out) == list_scenarios("builtin-longtail")


def test_longtail_logs_do_not_inherit_the_end_speed_drop(split):
    for t in LONGTAIL_TYPES:
        d = Draft(rng=np.random.default_rng([type_index(t), 0, 0]), scenario_type=t)
        BUILDERS[t](d)
        assert d.end_speed_drop is None, t
    # and so some logs end the window faster than they began it (the Test14 logs never do)
    gains = [_speed(s)[169] - _speed(s)[20] for ss in split.values() for s in ss]
    assert sum(g > 0.3 for g in gains) >= 10


def test_every_scenario_passes_the_generator_checks_and_is_deterministic(split, tmp_path):
    import hashlib

    from align2act.scenario_io import save_scenario
    for t, ss in split.items():
        for s in ss:
            assert check_scenario(s).ok, (t, s.metadata["seed"])
            assert np.all(np.isfinite(s.ego_states))
            for i in range(len(s.agents.ids)):  # agents move along their headings
                st = s.agents.states[:, i]
                moving = s.agents.valid[:, i] & (np.hypot(st[:, 3], st[:, 4]) > 0.5)
                dh = np.angle(np.exp(1j * (np.arctan2(st[moving, 4], st[moving, 3]) - st[moving, 2])))
                assert np.all(np.abs(dh) < 1e-6), (t, i)

    # the logged vehicles and objects never run into one another or into anyone (people on the sidewalk
    # walk past each other)
    from align2act.scenarios.checks import boxes_overlap
    for t, ss in split.items():
        for s in ss:
            a = s.agents
            corners = box_corners(np.nan_to_num(a.states[..., :3]), a.sizes[None, :, 0], a.sizes[None, :, 1])
            hit = boxes_overlap(corners[:, :, None], corners[:, None, :]) & a.valid[:, :, None] & a.valid[:, None, :]
            hit &= ~np.eye(len(a.ids), dtype=bool)[None]
            walker = a.types == int(AgentType.PEDESTRIAN)
            hit &= ~(walker[:, None] & walker[None, :])[None]
            assert not hit.any(), (t, s.metadata["seed"], [a.ids[i] for i in np.argwhere(hit)[0][1:]])

    def digest(s, name):
        return hashlib.sha256(save_scenario(s, tmp_path / name).read_bytes()).hexdigest()
    for t in LONGTAIL_TYPES:
        assert digest(generate(t, 3), "a") == digest(split[t][3], "b"), t


def test_stalled_vehicle_blocks_the_lane_and_the_expert_changes_lanes_and_back(split):
    for s in split["stalled_vehicle_blocking_lane"]:
        lane = s.route.lane_ids[0]
        target = s.map.lanes[lane].left_neighbor
        assert target == s.metadata["target_lane"] and target in s.map.lanes  # an adjacent lane, same direction
        lane_poly = _lane_poly(s, lane)
        ego_x = s.ego_states[20, :2]
        # a stationary vehicle in the ego's lane, ahead within 120 m (and a warning triangle)
        blocked = [j for j in np.nonzero(_stationary(s))[0] if s.agents.types[j] == int(AgentType.VEHICLE)
                   and _box(s, 20, j).intersection(lane_poly).area > 1.5
                   and 10 < np.linalg.norm(s.agents.states[20, j, :2] - ego_x) < 120]
        assert blocked, s.metadata["seed"]
        # it leaves the lane through the left neighbour and comes back to its own lane
        ks = np.arange(20, s.num_frames)
        in_target = [target in s.map.lanes_containing(s.ego_states[k, :2]) for k in ks]
        in_lane = [lane in s.map.lanes_containing(s.ego_states[k, :2]) for k in ks]
        first_target = int(np.argmax(in_target))
        assert any(in_target) and any(in_lane[first_target:]), s.metadata["seed"]
        # the route the planner is given stays on the blocked lane
        s_r, lat_r = ArcPath(s.route.centerline).project(s.map.lanes[lane].centerline[::10])
        assert np.abs(lat_r).max() < 0.05
        if s.metadata["variant"] == "wait_for_gap":
            # traffic passes in the target lane; the expert slows down and merges behind it
            assert _speed(s)[SIM].min() < 0.5 * _speed(s)[20], s.metadata["seed"]


def test_double_parked_truck_means_passing_over_the_centre_line_when_clear(split):
    for s in split["double_parked_truck_oncoming"]:
        lane = s.route.lane_ids[0]
        left = s.map.lanes[lane]
        oncoming = [i for i, ln in s.map.lanes.items()
                    if np.linalg.norm(ln.centerline[0] - left.centerline[-1]) < 8.0 and i != lane]
        assert len(s.map.lanes) == 2 and oncoming  # one lane each way
        truck = [j for j in np.nonzero(_stationary(s))[0] if s.agents.sizes[j, 0] >= 9.0]
        assert len(truck) == 1
        j = truck[0]
        # it reaches 1.35 m or more into the ego's lane: a nudge within the lane does not clear it
        _, lat = ArcPath(np.column_stack([left.centerline, np.zeros(len(left.centerline))])).project(
            box_corners(s.agents.states[0, j, :3], *s.agents.sizes[j]))
        assert lat.max() + _width(left) / 2 >= 1.34
        # the expert's footprint crosses the centre line (its left corners in the oncoming lane), its centre
        # never does, and it is back in its lane by the end of the log
        corners = _ego_corners(s, np.arange(s.num_frames))
        _, c_lat = ArcPath(s.route.centerline).project(corners.reshape(-1, 2))
        c_lat = c_lat.reshape(-1, 4)
        over = c_lat.max(axis=1) - _width(left) / 2 > 0.3
        assert over[SIM].any(), s.metadata["seed"]
        well_over = c_lat.max(axis=1) - _width(left) / 2 > 0.5
        _, e_lat = _route_offsets(s)
        assert e_lat.max() < _width(left) / 2 - 0.25 and abs(e_lat[-1]) < 0.1
        # while it is well over the centre line, no oncoming vehicle still to pass it is within 15 m
        route = ArcPath(s.route.centerline)
        for k in np.nonzero(well_over)[0]:
            s_ego = route.project(s.ego_states[k:k + 1, :2])[0][0]
            for i in range(len(s.agents.ids)):
                if i == j or not s.agents.valid[k, i] or s.agents.types[i] != int(AgentType.VEHICLE):
                    continue
                ahead = route.project(s.agents.states[k:k + 1, i, :2])[0][0] > s_ego
                if ahead and oncoming[0] in s.map.lanes_containing(s.agents.states[k, i, :2]):
                    assert _ego_box(s, k).distance(_box(s, k, i)) > 15.0, (s.metadata["seed"], k)
        if s.metadata["variant"] == "wait":
            # two or more oncoming vehicles go by the truck while the expert waits behind it, in its lane
            s_e = route.project(s.ego_states[:, :2])[0]
            s_truck = route.project(s.agents.states[:1, j, :2])[0][0]
            waiting = np.nonzero((e_lat < 0.2) & (s_e < s_truck))[0]
            passed = set()
            for i in range(len(s.agents.ids)):
                if i == j or s.agents.types[i] != int(AgentType.VEHICLE):
                    continue
                for k in waiting:
                    if s.agents.valid[k, i] and oncoming[0] in s.map.lanes_containing(s.agents.states[k, i, :2]) \
                            and abs(route.project(s.agents.states[k:k + 1, i, :2])[0][0] - s_truck) < 6.0:
                        passed.add(i)
            assert len(passed) >= 2, (s.metadata["seed"], passed)


def test_pedestrian_hidden_by_the_van_appears_late_and_the_expert_had_slowed(split):
    for s in split["pedestrian_behind_parked_van"]:
        van, ped = _agent(s, s.metadata["occluder_id"]), _agent(s, s.metadata["pedestrian_id"])
        assert s.agents.types[ped] == int(AgentType.PEDESTRIAN) and _stationary(s)[van]
        valid = s.agents.valid[:, ped]
        k_vis = int(np.argmax(valid))
        assert not valid[:20].any() and s.start_index < k_vis < 150  # not in the log before it steps out
        van_poly = _box(s, 0, van)
        p_vis = s.agents.states[k_vis, ped, :2]
        heading = s.agents.states[k_vis, ped, 2]
        before = p_vis - 0.5 * np.array([np.cos(heading), np.sin(heading)])  # where it was just before
        # from the ego (its front) over the second before it appears, the van hid that spot
        for k in range(k_vis - 10, k_vis):
            eye = rear_axle_to_center(s.ego_states[k, :3], FRONT)[:2]
            assert shapely.LineString([eye, before]).intersects(van_poly), (s.metadata["seed"], k)
        # late: an ego that had kept its speed would be under 3 s from the pedestrian when it appears
        v0 = _speed(s)[0]
        s_route, _ = ArcPath(s.route.centerline).project(np.array([p_vis]))
        s_ego0, _ = _route_offsets(s, slice(0, 1))
        assert (s_route[0] - s_ego0[0] - FRONT - v0 * k_vis * s.dt) / v0 < 3.0
        # the expert slowed down near the van before anything was visible, and gives the pedestrian room
        assert _speed(s)[k_vis] < 0.65 * v0
        front = ArcPath(s.route.centerline).project(rear_axle_to_center(s.ego_states[:, :3], FRONT)[:, :2])[0]
        s_van = ArcPath(s.route.centerline).project(s.agents.states[:1, van, :2])[0][0]
        passing = (front > s_van - s.agents.sizes[van, 0] / 2) & (front < s_route[0])
        assert passing.any() and _speed(s)[passing].max() <= s.metadata["slow_speed"] + 0.5
        assert min(_ego_box(s, k).distance(_box(s, k, ped)) for k in range(k_vis, s.num_frames)) > 2.0


def test_cut_in_with_a_short_gap_and_the_expert_yields(split):
    for s in split["cut_in_short_gap"]:
        lane = s.route.lane_ids[0]
        j = _agent(s, s.metadata["cut_in_id"])
        src = s.metadata["source_lane"]
        assert src in (s.map.lanes[lane].left_neighbor, s.map.lanes[lane].right_neighbor)
        assert src in s.map.lanes_containing(s.agents.states[20, j, :2])
        assert s.map.lanes_containing(s.agents.states[169, j, :2]) == [lane]
        # the moment its centre is in the ego's lane, the bumper gap to an ego that had kept its speed is short
        in_lane = np.array([lane in s.map.lanes_containing(s.agents.states[k, j, :2]) and
                            src not in s.map.lanes_containing(s.agents.states[k, j, :2]) for k in range(170)])
        k_in = int(np.argmax(in_lane[20:])) + 20
        route = ArcPath(s.route.centerline)
        s_cut = route.project(s.agents.states[k_in:k_in + 1, j, :2])[0][0] - s.agents.sizes[j, 0] / 2
        s_kept = route.project(s.ego_states[:1, :2])[0][0] + _speed(s)[0] * k_in * s.dt + FRONT
        assert s_cut - s_kept < 10.0, (s.metadata["seed"], s_cut - s_kept)
        # the expert yields: slows by 1 m/s or more, and keeps at least 3 m
        assert _speed(s)[SIM].min() < _speed(s)[20] - 1.0
        assert min(_ego_box(s, k).distance(_box(s, k, j)) for k in range(20, 170)) > 3.0


def test_unprotected_left_turn_waits_for_a_real_gap_in_dense_traffic(split):
    for s in split["unprotected_left_dense_oncoming"]:
        route = s.route.lane_ids
        assert s.map.lanes[route[1]].turn == "left"
        assert s.traffic_lights.at(20).state_of(route[0]) == LightState.GREEN  # permissive: no arrow
        conflict = _lane_poly(s, route[1])
        # the stream through the ego's turn: vehicles crossing its connector
        times = []
        for j in range(len(s.agents.ids)):
            inside = [k for k in range(0, s.num_frames, 2) if s.agents.valid[k, j]
                      and conflict.intersects(_box(s, k, j))]
            if inside and s.agents.types[j] == int(AgentType.VEHICLE) and not _stationary(s)[j]:
                times.append(inside[0] * s.dt)
        times = np.sort(times)
        gaps = np.diff(times)
        assert len(times) >= 4 and np.sum(gaps < 3.0) >= 2, (s.metadata["seed"], times)  # dense
        # the expert enters the turn only in the one long gap, and completes most of it in the log
        ego_in = [k for k in range(s.num_frames) if conflict.contains(shapely.Point(*s.ego_states[k, :2]))]
        t_in = ego_in[0] * s.dt
        prev, nxt = times[times <= t_in], times[times > t_in]
        assert len(nxt) == 0 or nxt[0] - (prev[-1] if len(prev) else -10.0) >= 6.0, (s.metadata["seed"], t_in)
        dh = np.angle(np.exp(1j * (s.ego_states[-1, 2] - s.ego_states[20, 2])))
        assert dh > 1.2, s.metadata["seed"]


def test_cones_narrow_the_lane_and_the_expert_nudges_slowly(split):
    for s in split["construction_cones_narrow_lane"]:
        lane = s.route.lane_ids[0]
        lane_poly = _lane_poly(s, lane)
        cones = [j for j in range(len(s.agents.ids)) if s.agents.types[j] == int(AgentType.STATIC_OBJECT)
                 and lane_poly.contains(shapely.Point(*s.agents.states[0, j, :2]))]
        assert len(cones) >= 8
        _, lat = ArcPath(s.route.centerline).project(s.agents.states[0, cones, :2])
        assert lat.max() > -_width(s.map.lanes[lane]) / 2 + 0.75  # reach 0.8 m or more into the lane
        _, e_lat = _route_offsets(s)
        assert e_lat.max() > 0.8 and abs(e_lat[-1]) < 0.1  # nudges left, comes back
        # at the work-zone speed while its front is alongside the cones
        route = ArcPath(s.route.centerline)
        front = route.project(rear_axle_to_center(s.ego_states[:, :3], FRONT)[:, :2])[0]
        s_cones = route.project(s.agents.states[0, cones, :2])[0]
        along = (front >= s_cones.min()) & (front <= s_cones.max())
        assert along.any() and _speed(s)[along].max() <= s.metadata["zone_speed"] + 0.5
        assert _speed(s)[along].max() < 0.75 * s.map.lanes[lane].speed_limit


def test_yellow_light_in_the_dilemma_zone(split):
    variants = set()
    for s in split["yellow_light_dilemma_zone"]:
        lane0 = s.route.lane_ids[0]
        k_y = next(k for k in range(s.num_frames) if s.traffic_lights.at(k).state_of(lane0) == LightState.YELLOW)
        assert 20 < k_y < 80
        line = next(sl for sl in s.map.stop_lines if lane0 in sl.lane_ids)
        path = ArcPath(s.route.centerline)
        s_line = path.project(line.line.mean(axis=0, keepdims=True))[0][0]
        front = path.project(rear_axle_to_center(s.ego_states[:, :3], FRONT)[:, :2])[0]
        v = _speed(s)
        variants.add(s.metadata["variant"])
        if s.metadata["variant"] == "stop":
            assert np.all(front < s_line) and v[-30:].max() < 0.05  # stopped at the line on red
        else:
            # too close to stop comfortably when it turned yellow: it crossed on yellow
            d = s_line - front[k_y]
            assert v[k_y] ** 2 / (2 * d) >= 3.0
            k_cross = int(np.argmax(front > s_line))
            assert s.traffic_lights.at(k_cross).state_of(lane0) == LightState.YELLOW
    assert variants == {"stop", "go"}


def test_lane_drop_merges_into_the_gap_of_a_dense_stream(split):
    for s in split["lane_drop_zipper_merge"]:
        ending, through = s.route.lane_ids
        assert through in s.map.lanes[ending].successors and s.map.lanes[ending].right_neighbor is None
        assert s.map.lanes[through].predecessors  # the through lane continues the left lane
        k_end = next(k for k in range(s.num_frames) if through in s.map.lanes_containing(s.ego_states[k, :2])
                     and ending not in s.map.lanes_containing(s.ego_states[k, :2]))
        assert k_end < 170, s.metadata["seed"]  # merged inside the window
        # a dense stream in the left lane: 6 or more vehicles, all but one time gap (the ego's) under 1.7 s
        route = ArcPath(s.route.centerline)
        seen = np.nonzero(s.agents.valid[20])[0]
        order = seen[np.argsort(route.project(s.agents.states[20, seen, :2])[0])]
        s_sorted = route.project(s.agents.states[20, order, :2])[0]
        bumper = np.diff(s_sorted) - (s.agents.sizes[order[1:], 0] + s.agents.sizes[order[:-1], 0]) / 2
        speed = np.hypot(*s.agents.states[20, order[0], 3:5])
        assert len(order) >= 6 and np.sum(bumper / speed > 1.7) == 1, (s.metadata["seed"], bumper / speed)
        gaps = [_ego_box(s, k_end).distance(_box(s, k_end, j)) for j in range(len(s.agents.ids))
                if s.agents.valid[k_end, j]]
        assert min(gaps) > 3.0


def test_lead_stopping_to_park(split):
    for s in split["lead_stopping_to_park"]:
        lane = s.route.lane_ids[0]
        lane_poly = _lane_poly(s, lane)
        j = 0  # the first agent is the lead
        assert lane_poly.contains(shapely.Point(*s.agents.states[20, j, :2]))
        assert np.hypot(*s.agents.states[-1, j, 3:5]) < 0.05  # parked...
        assert not lane_poly.intersects(_box(s, s.num_frames - 1, j))  # ...off the lane
        # the expert slows behind it, then passes it
        assert _speed(s)[SIM].min() < _speed(s)[20] - 0.5
        s_lead = ArcPath(s.route.centerline).project(s.agents.states[-1:, j, :2])[0][0]
        assert _route_offsets(s, slice(-1, None))[0][0] > s_lead


def test_emergency_vehicle_from_behind_and_the_expert_pulls_over(split):
    for s in split["emergency_vehicle_from_behind"]:
        lane = s.route.lane_ids[0]
        j = _agent(s, s.metadata["emergency_id"])
        route = ArcPath(s.route.centerline)
        s_ev, lat_ev = route.project(s.agents.states[:, j, :2])
        s_ego, lat_ego = route.project(s.ego_states[:, :2])
        # it comes up in the ego's lane from 25 m or more behind, much faster
        assert s_ev[20] < s_ego[20] - 25.0 and abs(lat_ev[20]) < 0.1
        assert np.hypot(*s.agents.states[20, j, 3:5]) > 1.5 * _speed(s)[20]
        assert lane in s.map.lanes_containing(s.agents.states[20, j, :2])
        # as it goes by, the expert is pulled over (2 m or more to the right) and slow, with room beside it
        k_by = int(np.argmin(np.abs(s_ev - s_ego)[20:170])) + 20
        assert lat_ego[k_by] < -2.0 and _speed(s)[k_by] < 0.6 * _speed(s)[20], s.metadata["seed"]
        assert _ego_box(s, k_by).distance(_box(s, k_by, j)) > 0.5
        assert abs(lat_ego[169]) < 0.1  # and back in its lane inside the window


@pytest.mark.slow
def test_log_replay_with_perfect_tracking_scores_at_least_99(split):
    from align2act.metrics import evaluate
    from align2act.sim import get_planner, simulate
    scores = {}
    for t, ss in split.items():
        for s in ss:
            m = evaluate(simulate(s, get_planner("log_replay"), mode="nonreactive", controller="perfect"), s)
            scores[(t, s.metadata["seed"])] = m.cls
            assert m.cls >= 0.99, (t, s.metadata["seed"], {k: v for k, v in m.terms.items() if v < 1})
    assert np.mean(list(scores.values())) >= 0.99


@pytest.mark.slow
def test_parked_vehicles_stay_put_in_reactive_simulation(split):
    # nuPlan-style IDM agents would drive a double-parked truck away; the scenario marks it parked
    from align2act.sim import get_planner, simulate
    s = split["double_parked_truck_oncoming"][0]
    ids = s.metadata["parked_agent_ids"]
    h = simulate(s, get_planner("log_replay"), mode="reactive", controller="perfect")
    for i in ids:
        j = _agent(s, i)
        assert np.allclose(h.agent_states[:, j, :2], s.agents.states[0, j, :2]), i
    moving = [j for j in range(len(s.agents.ids)) if s.agents.ids[j] not in ids and not _stationary(s)[j]
              and s.agents.types[j] == int(AgentType.VEHICLE) and s.agents.valid[20, j]]
    assert moving and any(np.linalg.norm(h.agent_states[-1, j, :2] - h.agent_states[0, j, :2]) > 10 for j in moving)

