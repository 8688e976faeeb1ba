"""Hand-made CommonRoad 2020a XML for the importer tests: a two-lane approach to a signalised junction.

Lanelets (x along the road, 3.5 m lanes): 1 (right lane, y 0) and 4 (left lane, y 3.5) run from x = -80 to
0; 1 continues straight into 2, 4 into 6 (straight) and 5 (a left turn). Lights: 50 (direction all) on 1
with a stop line at x = -1; 51 (direction left) on 4, no stop line; 52 referenced by no lanelet; 53
inactive. The ego starts at x = -60 in lane 1 at 8 m/s; the goal region covers x 30..40 of lanelet 2.
"""

from __future__ import annotations

import numpy as np


def _points(xy) -> str:
    return "".join(f"<point><x>{x:.4f}</x><y>{y:.4f}</y></point>" for x, y in xy)


def _lanelet(lid, left, right, successors=(), predecessors=(), adj_left=None, adj_right=None, lights=(), stop_line=None,
             types=("urban",), speed_sign=None) -> str:
    parts = [f'<lanelet id="{lid}">', f"<leftBound>{_points(left)}<lineMarking>dashed</lineMarking></leftBound>",
             f"<rightBound>{_points(right)}<lineMarking>solid</lineMarking></rightBound>"]
    parts += [f'<predecessor ref="{s}"/>' for s in predecessors]
    parts += [f'<successor ref="{s}"/>' for s in successors]
    if adj_left is not None:
        parts.append(f'<adjacentLeft ref="{adj_left}" drivingDir="same"/>')
    if adj_right is not None:
        parts.append(f'<adjacentRight ref="{adj_right}" drivingDir="same"/>')
    if stop_line is not None:
        refs = "".join(f'<trafficLightRef ref="{i}"/>' for i in lights)
        parts.append(f"<stopLine>{_points(stop_line)}<lineMarking>solid</lineMarking>{refs}</stopLine>")
    parts += [f"<laneletType>{t}</laneletType>" for t in types]
    if speed_sign is not None:
        parts.append(f'<trafficSignRef ref="{speed_sign}"/>')
    parts += [f'<trafficLightRef ref="{i}"/>' for i in lights]
    parts.append("</lanelet>")
    return "".join(parts)


def _straight(x0, x1, y_right, n=9):
    x = np.linspace(x0, x1, n)
    return np.column_stack([x, np.full(n, y_right + 3.5)]), np.column_stack([x, np.full(n, y_right)])


def _left_turn(n=12):
    """A quarter circle turning left from (0, 3.5) heading +x, radius 15 (lane 3.5 m wide)."""
    a = np.linspace(-np.pi / 2, 0.0, n)
    centre = np.array([0.0, 3.5 + 15.0])
    left = centre + (15.0 - 1.75) * np.column_stack([np.cos(a), np.sin(a)])
    right = centre + (15.0 + 1.75) * np.column_stack([np.cos(a), np.sin(a)])
    return left, right


def _light(lid, direction="all", active=True, cycle=(("red", 30), ("redYellow", 5), ("green", 40), ("yellow", 10)),
           offset=5) -> str:
    els = "".join(f"<cycleElement><duration>{d}</duration><color>{c}</color></cycleElement>" for c, d in cycle)
    return (f'<trafficLight id="{lid}"><cycle>{els}<timeOffset>{offset}</timeOffset></cycle>'
            f"<position><point><x>0.0</x><y>-2.0</y></point></position><direction>{direction}</direction>"
            f"<active>{'true' if active else 'false'}</active></trafficLight>")


def _state(x, y, h, v, k, tag="state") -> str:
    return (f"<{tag}><position><point><x>{x:.4f}</x><y>{y:.4f}</y></point></position>"
            f"<orientation><exact>{h:.4f}</exact></orientation><time><exact>{k}</exact></time>"
            f"<velocity><exact>{v:.4f}</exact></velocity><acceleration><exact>0.0</exact></acceleration></{tag}>")


def _obstacle(oid, x0, y, v, steps, kind="car", length=4.5, width=2.0) -> str:
    traj = "".join(_state(x0 + v * 0.1 * k, y, 0.0, v, k) for k in range(1, steps))
    return (f'<dynamicObstacle id="{oid}"><type>{kind}</type><shape><rectangle><length>{length}</length>'
            f"<width>{width}</width></rectangle></shape>{_state(x0, y, 0.0, v, 0, 'initialState')}"
            f"<trajectory>{traj}</trajectory></dynamicObstacle>")


CYCLE = (("red", 30), ("redYellow", 5), ("green", 40), ("yellow", 10))  # light 50's cycle, offset 5 steps


def junction_xml(steps: int = 120, overlap_obstacle: bool = False, lights: bool = True, tags: str = "urban",
                 lanelet_types=("urban",), speed_limit: float | None = None, cycle_50=CYCLE) -> str:
    """The scenario as CommonRoad 2020a XML text (see the module doc)."""
    l1, r1 = _straight(-80, 0, -1.75)
    l4, r4 = _straight(-80, 0, 1.75)
    l2, r2 = _straight(0, 80, -1.75)
    l6, r6 = _straight(0, 80, 1.75)
    l5, r5 = _left_turn()
    sign = 40 if speed_limit is not None else None
    lanelets = [
        _lanelet(1, l1, r1, (2,), adj_left=4, lights=(50,) if lights else (), types=lanelet_types, speed_sign=sign,
                 stop_line=[(-1.0, 1.75), (-1.0, -1.75)] if lights else None),
        _lanelet(4, l4, r4, (6, 5), adj_right=1, lights=(51,) if lights else (), types=lanelet_types, speed_sign=sign),
        _lanelet(2, l2, r2, predecessors=(1,), adj_left=6, types=lanelet_types),
        _lanelet(6, l6, r6, predecessors=(4,), adj_right=2, types=lanelet_types),
        _lanelet(5, l5, r5, predecessors=(4,), types=lanelet_types),
    ]
    signs = ""
    if speed_limit is not None:
        signs = (f'<trafficSign id="40"><trafficSignElement><trafficSignID>274</trafficSignID><additionalValue>'
                 f"{speed_limit}</additionalValue></trafficSignElement><position><point><x>-80</x><y>-2</y></point>"
                 "</position><virtual>false</virtual></trafficSign>")
    light_xml = ""
    if lights:
        light_xml = _light(50, cycle=cycle_50) + _light(51, "left", offset=0) + _light(52) + _light(53, active=False)
    obstacles = _obstacle(100, -30.0, 0.0, 6.0, steps) + _obstacle(101, -50.0, 3.5, 9.0, steps)
    if overlap_obstacle:  # a parked car the ego starts inside of
        obstacles += _obstacle(102, -57.5, 0.3, 0.0, steps)
    goal = _points([(30, -1.75), (40, -1.75), (40, 1.75), (30, 1.75), (30, -1.75)])
    problem = (f'<planningProblem id="900">{_state(-60.0 - 1.461, 0.0, 0.0, 8.0, 0, "initialState")}'
               f"<goalState><time><intervalStart>0</intervalStart><intervalEnd>{steps}</intervalEnd></time>"
               f"<position><polygon>{goal}</polygon></position></goalState></planningProblem>")
    # box centre at x = -58.539
    problem = problem.replace("<position><point><x>-61.4610", "<position><point><x>-58.5390")
    tag_xml = "".join(f"<{t}/>" for t in tags.split())
    return ("<?xml version='1.0' encoding='UTF-8'?>"
            '<commonRoad timeStepSize="0.1" commonRoadVersion="2020a" author="test" affiliation="test" '
            'source="hand-made" benchmarkID="ZAM_Junction-1_1_T-1" date="2026-12-16">'
            f"<location><geoNameId>-999</geoNameId><gpsLatitude>999</gpsLatitude><gpsLongitude>999</gpsLongitude>"
            f"</location><scenarioTags>{tag_xml}</scenarioTags>"
            + "".join(lanelets) + signs + light_xml + obstacles + problem + "</commonRoad>")
