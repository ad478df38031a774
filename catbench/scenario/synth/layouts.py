"""The five road layouts: each returns the map and the (lanes, s0) routes of the SDC and of the adversary."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from catbench.constants import DT, N_FRAMES
from catbench.scenario.synth.roads import _lane_path, _Map, _road
from catbench.scenario.synth.shapes import _arc, _bezier_turn, _chain, _line, _offset, _resample, _rotate, _turn_speed
from catbench.scenario.types import (
    LaneState,
    MapFeatureType,
)

YELLOW_S, ALL_RED_S = 3.0, 1.0
_FREEWAY = MapFeatureType.LANE_FREEWAY


Route = tuple[list[int], float]


def _straight(rng: np.random.Generator) -> tuple[_Map, Route, Route]:
    m = _Map()
    n, w = int(rng.integers(2, 4)), rng.uniform(3.5, 3.75)
    length = rng.uniform(380.0, 460.0)
    cuts = np.sort(rng.uniform(0.2, 0.8, int(rng.integers(1, 3))) * length)
    cuts = tuple(cuts[:1]) if len(cuts) == 2 and cuts[1] - cuts[0] < 40.0 else tuple(cuts)  # no stub lanes
    fwd, _ = _road(m, _line((0.0, 0.0), (length, 0.0)), n, n, w, rng.uniform(13.0, 20.0), cuts=cuts)
    i = int(rng.integers(n))
    j = i + 1 if i == 0 or (i < n - 1 and rng.random() < 0.5) else i - 1
    s0 = rng.uniform(70.0, 120.0)
    return m, (fwd[i], s0), (fwd[j], s0 + rng.choice([-1.0, 1.0]) * rng.uniform(8.0, 30.0))


def _curve(rng: np.random.Generator) -> tuple[_Map, Route, Route]:
    m = _Map()
    n, w = int(rng.integers(1, 3)), rng.uniform(3.5, 3.75)
    radius, sign = rng.uniform(40.0, 120.0), rng.choice([-1.0, 1.0])
    sweep = rng.uniform(np.radians(60), np.radians(120))
    l_in, l_out = rng.uniform(90.0, 140.0), rng.uniform(100.0, 150.0)
    a0 = -sign * np.pi / 2
    arc = _arc((l_in, sign * radius), radius, a0, a0 + sign * sweep)
    heading = np.array([np.cos(sign * sweep), np.sin(sign * sweep)])
    ref = _chain(_line((0.0, 0.0), (l_in, 0.0)), arc, _line(arc[-1], arc[-1] + l_out * heading))
    speed = float(np.clip(min(rng.uniform(13.0, 20.0), np.sqrt(3.0 * (radius - n * w))), 11.0, 20.0))
    fwd, bwd = _road(m, ref, n, n, w, speed, cuts=(l_in, l_in + radius * sweep))
    i = int(rng.integers(n))
    sdc = _lane_path(m, fwd[i])
    s0 = rng.uniform(50.0, 90.0)
    if n == 2:
        j = 1 - i
        return m, (fwd[i], s0), (fwd[j], s0 + rng.choice([-1.0, 1.0]) * rng.uniform(8.0, 30.0))
    ahead = sdc.at(np.array(s0 + rng.uniform(40.0, 110.0)))
    adv = _lane_path(m, bwd[0])
    return m, (fwd[i], s0), (bwd[0], adv.s_near(np.array([ahead[0], ahead[1]])))


def _signal_plan(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Two phases: the SDC's group ("NS") is green over [t0, t1), then yellow, all red, and "EW" green."""
    t = np.arange(N_FRAMES) * DT
    t0 = -rng.uniform(1.0, 20.0) if rng.random() < 0.75 else rng.uniform(1.0, 3.5)
    t1 = max(t0, 0.0) + rng.uniform(8.0, 25.0)

    def states(green_from: float, green_to: float) -> np.ndarray:
        out = np.full(N_FRAMES, LaneState.STOP, np.int8)
        out[(t >= green_from) & (t < green_to)] = LaneState.GO
        out[(t >= green_to) & (t < green_to + YELLOW_S)] = LaneState.CAUTION
        return out

    ns = states(t0, t1)
    ew = states(t1 + YELLOW_S + ALL_RED_S, np.inf)
    ew_before = states(-np.inf, t0 - YELLOW_S - ALL_RED_S)
    before = t < t0
    ew[before] = ew_before[before]
    return {"NS": ns, "EW": ew}


def _intersection(rng: np.random.Generator) -> tuple[_Map, Route, Route]:
    """A 4-way signalised junction; arm k = 0, 1, 2, 3 points south, east, north, west (geometry built for arm 0
    and rotated by k * 90 degrees). The SDC approaches from the south."""
    m = _Map()
    n, w = int(rng.integers(1, 3)), rng.uniform(3.5, 3.75)
    r_c, cw = rng.uniform(5.0, 9.0), rng.uniform(3.0, 4.5)
    big_w = n * w
    h = big_w + r_c  # where the curb corners start
    d = h + 1.0 + cw  # stop lines, just before the crosswalks
    speed = rng.uniform(11.0, 16.0)
    arm_len = rng.uniform(100.0, 140.0, 4)
    arms = []
    for k in range(4):
        ref = _rotate(_line((0.0, -d), (0.0, -arm_len[k])), k * np.pi / 2)
        arms.append(_road(m, ref, n, n, w, speed, edges=(False, False)))  # (outbound, inbound)
    conn: dict[tuple[int, str, int], int] = {}
    r_right = r_c + 0.5 * w
    for k in range(4):
        rot, group = k * np.pi / 2, "NS" if k % 2 == 0 else "EW"
        for i in range(n):
            x = (i + 0.5) * w
            conn[k, "through", i] = m.connector(
                arms[k][1][i][-1],
                arms[(k + 2) % 4][0][i][0],
                _rotate(_line((x, -d), (x, d)), rot),
                priority=2,
                signal=group,
                movement="through",
            )
        x = big_w - 0.5 * w
        right = _chain(_line((x, -d), (x, -h)), _arc((h, -h), r_right, np.pi, np.pi / 2), _line((h, -x), (d, -x)))
        conn[k, "right", n - 1] = m.connector(
            arms[k][1][n - 1][-1],
            arms[(k + 1) % 4][0][n - 1][0],
            _rotate(right, rot),
            cruise=_turn_speed(r_right, speed),
            priority=2,
            signal=group,
            movement="right",
        )
        left, radius = _bezier_turn((0.5 * w, -d), (0.0, 1.0), (-d, 0.5 * w), (-1.0, 0.0))
        conn[k, "left", 0] = m.connector(
            arms[k][1][0][-1],
            arms[(k + 3) % 4][0][0][0],
            _rotate(left, rot),
            cruise=_turn_speed(radius, speed),
            priority=1,
            signal=group,
            movement="left",
        )
        corner = _chain(
            _line((big_w, -arm_len[k]), (big_w, -h)),
            _arc((h, -h), r_c, np.pi, np.pi / 2),
            _line((h, -big_w), (arm_len[(k + 1) % 4], -big_w)),
        )
        m.edges.append(_resample(_rotate(corner, rot)))
        y0, y1 = -(h + 0.5), -(h + 0.5 + cw)
        xs = big_w + 0.5
        m.crosswalks.append(_rotate(np.array([[-xs, y0], [xs, y0], [xs, y1], [-xs, y1]]), rot))
        m.walkways.append(_rotate(_line((-big_w - 3.0, 0.5 * (y0 + y1)), (big_w + 3.0, 0.5 * (y0 + y1))), rot))
    m.signal_plan = _signal_plan(rng)
    return (m, *_intersection_routes(m, arms, conn, n, rng))


def _intersection_routes(m: _Map, arms, conn, n: int, rng: np.random.Generator) -> tuple[Route, Route]:
    """The SDC's and the adversary's routes through the 4-way junction: the SDC goes through, left or right from
    the south; the adversary is the opposing traffic that crosses it."""
    south_in, north_in = arms[0][1], arms[2][1]
    variant = rng.choice(["through", "left", "right"])
    sdc_lane = n - 1 if variant == "right" else 0
    sdc_lanes = [south_in[sdc_lane][0], conn[0, variant, sdc_lane]]
    sdc_lanes.append(m.lanes[sdc_lanes[-1]].exits[0])
    if variant == "left":  # the opposing through traffic; the SDC turns after it, in a gap of the oncoming flow
        adv_lanes = [north_in[0][0], conn[2, "through", 0]]
        m.quiet = {lane[0]: 120.0 for lane in north_in}
    else:  # the opposing left turn, across the SDC's path or into its exit road
        adv_lanes = [north_in[0][0], conn[2, "left", 0]]
    adv_lanes.append(m.lanes[adv_lanes[-1]].exits[0])
    sdc_s0 = m.lanes[sdc_lanes[0]].length - rng.uniform(15.0, 45.0)
    adv_s0 = m.lanes[adv_lanes[0]].length - rng.uniform(5.0, 30.0)
    return (sdc_lanes, sdc_s0), (adv_lanes, adv_s0)


def _t_junction_markings(
    m: _Map,
    lengths: tuple[float, float, float],
    half: tuple[float, float],
    corner: tuple[float, float],
    r_c: float,
    cw: float,
    d_y: float,
) -> None:
    """The T-junction's road edges (rounded corners of radius r_c), crosswalks of width cw, walkways, stop sign."""
    l_w, l_e, l_s = lengths
    w_m, w_s = half
    h_m, h_s = corner
    m.edges.append(_resample(_line((-l_w, w_m), (l_e, w_m))))
    m.edges.append(
        _resample(
            _chain(
                _line((-l_w, -w_m), (-h_s, -w_m)),
                _arc((-h_s, -h_m), r_c, np.pi / 2, 0.0),
                _line((-w_s, -h_m), (-w_s, -l_s)),
            )
        )
    )
    m.edges.append(
        _resample(
            _chain(
                _line((w_s, -l_s), (w_s, -h_m)),
                _arc((h_s, -h_m), r_c, np.pi, np.pi / 2),
                _line((h_s, -w_m), (l_e, -w_m)),
            )
        )
    )
    y0, y1, xs = -(h_m + 0.5), -(h_m + 0.5 + cw), w_s + 0.5
    m.crosswalks.append(np.array([[-xs, y0], [xs, y0], [xs, y1], [-xs, y1]]))
    m.walkways.append(_line((-w_s - 3.0, 0.5 * (y0 + y1)), (w_s + 3.0, 0.5 * (y0 + y1))))
    for sign in (-1.0, 1.0):
        x0, x1, ys = sign * (h_s + 0.5), sign * (h_s + 0.5 + cw), w_m + 0.5
        m.crosswalks.append(np.array([[x0, -ys], [x0, ys], [x1, ys], [x1, -ys]]))
        m.walkways.append(_line((0.5 * (x0 + x1), -w_m - 3.0), (0.5 * (x0 + x1), w_m + 3.0)))
    m.stop_signs.append(np.array([w_s + 1.0, -d_y]))


@dataclass(frozen=True)
class _TLanes:
    """The T-junction's lanes: per road and direction the lane pieces of each lane (index 0 = innermost), and the
    connectors through the junction."""

    eb_in: list
    eb_out: list
    wb_in: list
    wb_out: list
    nb_in: list
    sb_out: list
    through_eb: list
    through_wb: list
    wb_left: int
    stem_left: int
    stem_right: int


def _t_junction_routes(m: _Map, rng: np.random.Generator, tl: _TLanes) -> tuple[_Map, Route, Route]:
    """One of five SDC / adversary pairings: the SDC through on the main road or turning out of the stem."""
    eb_in, eb_out, wb_in, wb_out, nb_in, sb_out = tl.eb_in, tl.eb_out, tl.wb_in, tl.wb_out, tl.nb_in, tl.sb_out
    n_m, n_s = len(eb_in), len(nb_in)
    variant = int(rng.integers(5))
    if variant <= 2:  # SDC on the main road eastbound, through the junction
        i = n_m - 1 if variant == 1 else 0
        sdc = [eb_in[i][0], tl.through_eb[i], eb_out[i][0]]
        sdc_s0 = m.lanes[eb_in[i][0]].length - rng.uniform(15.0, 50.0)
        if variant == 0:
            adv = [nb_in[0][0], tl.stem_left, wb_out[0][0]]
        elif variant == 1:
            adv = [nb_in[n_s - 1][0], tl.stem_right, eb_out[n_m - 1][0]]
        else:
            adv = [wb_in[0][0], tl.wb_left, sb_out[0][0]]
        adv_s0 = m.lanes[adv[0]].length - rng.uniform(5.0, 25.0)
    else:  # SDC from the stem, turning into the main road; the adversary has the priority
        if variant == 3:
            sdc = [nb_in[0][0], tl.stem_left, wb_out[0][0]]
            j = int(rng.integers(n_m))
            adv = (
                [wb_in[j][0], tl.through_wb[j], wb_out[j][0]]
                if rng.random() < 0.5
                else [eb_in[0][0], tl.through_eb[0], eb_out[0][0]]
            )
        else:
            sdc = [nb_in[n_s - 1][0], tl.stem_right, eb_out[n_m - 1][0]]
            adv = [eb_in[n_m - 1][0], tl.through_eb[n_m - 1], eb_out[n_m - 1][0]]
        sdc_s0 = m.lanes[sdc[0]].length - rng.uniform(5.0, 20.0)
        adv_s0 = m.lanes[adv[0]].length - rng.uniform(25.0, 60.0)
        m.quiet = {lane[0]: 120.0 for lane in (*eb_in, *wb_in)}  # it turns after the adversary, in a gap
    return m, (sdc, sdc_s0), (adv, adv_s0)


def _t_junction(rng: np.random.Generator) -> tuple[_Map, Route, Route]:
    """A main road along x with a stem to the south; the stem yields (stop sign), left turns yield to through."""
    m = _Map()
    w = rng.uniform(3.5, 3.75)
    n_m, n_s = int(rng.integers(1, 3)), int(rng.integers(1, 3))
    r_c, cw = rng.uniform(5.0, 9.0), rng.uniform(3.0, 4.5)
    w_m, w_s = n_m * w, n_s * w
    h_m, h_s = w_m + r_c, w_s + r_c
    d_x, d_y = h_s + 1.0 + cw, h_m + 1.0 + cw
    speed = rng.uniform(11.0, 16.0)
    l_w, l_e, l_s = rng.uniform(110.0, 150.0, 3)
    west = _road(m, _line((-d_x, 0.0), (-l_w, 0.0)), n_m, n_m, w, speed, edges=(False, False))
    east = _road(m, _line((d_x, 0.0), (l_e, 0.0)), n_m, n_m, w, speed, edges=(False, False))
    stem = _road(m, _line((0.0, -d_y), (0.0, -l_s)), n_s, n_s, w, speed, edges=(False, False))
    eb_in, eb_out, wb_in, wb_out = west[1], east[0], east[1], west[0]
    nb_in, sb_out = stem[1], stem[0]
    r_right = r_c + 0.5 * w
    through_eb = [
        m.connector(
            eb_in[i][-1],
            eb_out[i][0],
            _line(m.lanes[eb_in[i][-1]].points[-1], m.lanes[eb_out[i][0]].points[0]),
            priority=3,
            movement="through",
        )
        for i in range(n_m)
    ]
    through_wb = [
        m.connector(
            wb_in[i][-1],
            wb_out[i][0],
            _line(m.lanes[wb_in[i][-1]].points[-1], m.lanes[wb_out[i][0]].points[0]),
            priority=3,
            movement="through",
        )
        for i in range(n_m)
    ]
    y, x = -(w_m - 0.5 * w), -(w_s - 0.5 * w)
    eb_right_pts = _chain(
        _line((-d_x, y), (-h_s, y)), _arc((-h_s, -h_m), r_right, np.pi / 2, 0.0), _line((x, -h_m), (x, -d_y))
    )
    m.connector(
        eb_in[n_m - 1][-1],
        sb_out[n_s - 1][0],
        eb_right_pts,
        cruise=_turn_speed(r_right, speed),
        priority=3,
        movement="right",
    )
    pts, radius = _bezier_turn((d_x, 0.5 * w), (-1.0, 0.0), (-0.5 * w, -d_y), (0.0, -1.0))
    wb_left = m.connector(
        wb_in[0][-1], sb_out[0][0], pts, cruise=_turn_speed(radius, speed), priority=2, movement="left"
    )
    x, y = w_s - 0.5 * w, -(w_m - 0.5 * w)
    stem_right_pts = _chain(
        _line((x, -d_y), (x, -h_m)), _arc((h_s, -h_m), r_right, np.pi, np.pi / 2), _line((h_s, y), (d_x, y))
    )
    stem_right = m.connector(
        nb_in[n_s - 1][-1],
        eb_out[n_m - 1][0],
        stem_right_pts,
        cruise=_turn_speed(r_right, speed),
        priority=1,
        movement="right",
    )
    pts, radius = _bezier_turn((0.5 * w, -d_y), (0.0, 1.0), (-d_x, 0.5 * w), (-1.0, 0.0))
    stem_left = m.connector(
        nb_in[0][-1], wb_out[0][0], pts, cruise=_turn_speed(radius, speed), priority=0, movement="left"
    )

    _t_junction_markings(m, (l_w, l_e, l_s), (w_m, w_s), (h_m, h_s), r_c, cw, d_y)
    lanes = _TLanes(eb_in, eb_out, wb_in, wb_out, nb_in, sb_out, through_eb, through_wb, wb_left, stem_left, stem_right)
    return _t_junction_routes(m, rng, lanes)


def _merge(rng: np.random.Generator) -> tuple[_Map, Route, Route]:
    """A one-way freeway carriageway (+x) with an on-ramp joining its rightmost lane at x_m."""
    m = _Map()
    n, w = int(rng.integers(2, 4)), rng.uniform(3.5, 3.75)
    length, x_m = rng.uniform(380.0, 440.0), rng.uniform(170.0, 210.0)
    speed, ramp_speed = rng.uniform(18.0, 20.0), rng.uniform(13.0, 16.0)
    fwd, _ = _road(m, _line((0.0, 0.0), (length, 0.0)), n, 0, w, speed, kind=_FREEWAY, cuts=(x_m,), edges=(True, False))
    main_up, merged = fwd[n - 1][0], fwd[n - 1][1]
    x_m = float(m.lanes[merged].points[0, 0])
    y_r = -(n - 0.5) * w
    radius, alpha = rng.uniform(250.0, 400.0), np.radians(rng.uniform(6.0, 10.0))
    u1, u_total = radius * np.tan(alpha), rng.uniform(130.0, 160.0)
    u = np.linspace(u_total, 0.0, int(u_total / 0.25) + 1)
    lateral = np.where(u <= u1, u**2 / (2 * radius), u1**2 / (2 * radius) + (u - u1) * u1 / radius)
    ramp_ref = np.stack([x_m - u, y_r - lateral], axis=1)
    ramp_pts = _resample(ramp_ref)
    ramp_pts[-1] = m.lanes[merged].points[0]
    ramp = m.add_lane(ramp_pts, 0.5 * w, ramp_speed, _FREEWAY)
    m.connect(ramp, merged)
    ramp_left, ramp_right = _offset(ramp_ref, 0.5 * w), _offset(ramp_ref, -0.5 * w)
    gore = int(np.argmax(ramp_left[:, 1] >= -n * w))  # where the ramp's left edge meets the carriageway's right edge
    gore_pt = np.array(
        [np.interp(-n * w, ramp_left[gore - 1 : gore + 1, 1], ramp_left[gore - 1 : gore + 1, 0]), -n * w]
    )
    m.edges.append(_resample(_line((0.0, -n * w), gore_pt)))
    m.edges.append(_resample(np.concatenate([ramp_left[:gore], gore_pt[None]])))
    m.edges.append(_resample(_chain(ramp_right, _line(ramp_right[-1], (length, -n * w)))))
    m.lines.append(
        (MapFeatureType.ROAD_LINE_SOLID_SINGLE_WHITE, _resample(np.concatenate([gore_pt[None], ramp_left[gore:]])))
    )

    d_sdc = rng.uniform(40.0, 100.0)
    d_adv = d_sdc + rng.choice([-1.0, 1.0]) * rng.uniform(10.0, 25.0)
    main_route = [main_up, merged]
    ramp_route = [ramp, merged]
    if rng.random() < 0.5:
        sdc, adv = (main_route, m.lanes[main_up].length - d_sdc), (ramp_route, m.lanes[ramp].length - d_adv)
    else:
        sdc, adv = (ramp_route, m.lanes[ramp].length - d_sdc), (main_route, m.lanes[main_up].length - d_adv)
    return m, sdc, adv


_BUILDERS = {
    "straight": _straight,
    "curve": _curve,
    "intersection": _intersection,
    "t_junction": _t_junction,
    "merge": _merge,
}
