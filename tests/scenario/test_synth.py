"""The synthetic bank: layouts, determinism, bank round trip, and that the scenes hold WOMD's physical invariants.

Geometry checks here are written independently of the generator: boxes by their corners and a polygon separating-axis
test, distances to segments by projection, kinematics by finite differences of the logged positions.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from catbench.constants import CURRENT_INDEX, DT, N_FRAMES
from catbench.scenario.bank import Bank, hash_split
from catbench.scenario.io import scenario_to_arrays
from catbench.scenario.synth import (
    ADVERSARY_NEAR,
    LAYOUTS,
    build_synthetic_bank,
    generate_scenario,
    synthetic_scenarios,
)
from catbench.scenario.types import (
    LANE_TYPES,
    ROAD_EDGE_TYPES,
    AgentType,
    LaneState,
    MapFeatureType,
    Scenario,
    wrap_angle,
)

# ---------------------------------------------------------------------------------------------------------------
# independent geometry


def corners(x, y, yaw, length, width) -> np.ndarray:
    """[..., 4, 2] box corners, counter-clockwise from front-left."""
    x, y, yaw = np.asarray(x, float), np.asarray(y, float), np.asarray(yaw, float)
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float) * 0.5
    lx = local[:, 0] * np.asarray(length, float)[..., None]
    ly = local[:, 1] * np.asarray(width, float)[..., None]
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    return np.stack([x[..., None] + c * lx - s * ly, y[..., None] + s * lx + c * ly], axis=-1)


def polygons_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis test of convex polygons a [..., K, 2] and b [..., M, 2] over their edge normals."""
    separated = np.zeros(a.shape[:-2], bool)
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=-2) - poly
        normals = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)
        for k in range(poly.shape[-2]):
            axis = normals[..., k, :][..., None, :]
            pa, pb = (a * axis).sum(-1), (b * axis).sum(-1)
            separated |= (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return ~separated


def segment_hits_polygon(seg: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """seg [S, 2, 2] against one convex polygon [K, 2]: True where the segment touches the polygon."""
    d = seg[:, 1] - seg[:, 0]
    axes = [np.stack([-d[:, 1], d[:, 0]], axis=1)]
    edges = np.roll(poly, -1, axis=0) - poly
    axes += [np.broadcast_to(np.array([-e[1], e[0]]), d.shape) for e in edges]
    separated = np.zeros(len(seg), bool)
    for axis in axes:
        ps = (seg * axis[:, None]).sum(-1)
        pp = poly @ axis.T  # [K, S]
        separated |= (ps.max(1) < pp.min(0)) | (pp.max(0) < ps.min(1))
    return ~separated


def point_segment_distance(p: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """[N] distance of points p [N, 2] to the nearest of the segments seg [S, 2, 2]."""
    a, b = seg[:, 0], seg[:, 1]
    ab = b - a
    t = np.clip(((p[:, None] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12)[None], 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(p[:, None] - closest, axis=-1).min(axis=1)


def lane_segments(scenario: Scenario) -> np.ndarray:
    return scenario.road_map.segments(LANE_TYPES).astype(np.float64)


# ---------------------------------------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def scenes(synthetic_bank: Bank) -> list[Scenario]:
    return list(synthetic_bank.scenarios())


@pytest.fixture(scope="module")
def small_banks(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("synth-det")
    return (
        Bank(build_synthetic_bank(root / "a", n=5, seed=3)),
        Bank(build_synthetic_bank(root / "b", n=5, seed=3)),
        Bank(build_synthetic_bank(root / "c", n=5, seed=4)),
    )


# ---------------------------------------------------------------------------------------------------------------
# bank


def test_five_scenes_cover_the_five_layouts(small_banks):
    bank = small_banks[0]
    sources = [bank.load(i).source for i in bank.ids()]
    assert sorted(sources) == sorted(f"synthetic:{layout}" for layout in LAYOUTS)
    assert bank.ids() == [f"synth-3-{k}-{layout}" for k, layout in enumerate(LAYOUTS)]
    assert bank.source.startswith("synthetic")
    assert len(set(LAYOUTS)) == 5


def test_same_seed_gives_byte_identical_bank_and_another_seed_does_not(small_banks):
    a, b, c = small_banks

    def file_hashes(bank: Bank) -> dict[str, str]:
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted((bank.path / "scenarios").iterdir())}

    assert file_hashes(a) == file_hashes(b)
    assert (a.path / "manifest.json").read_bytes() == (b.path / "manifest.json").read_bytes()
    assert a.sha256 == b.sha256
    assert a.sha256 != c.sha256
    assert set(file_hashes(a).values()).isdisjoint(file_hashes(c).values())


def test_bank_round_trip_equals_the_generated_arrays(synthetic_bank: Bank):
    generated = list(synthetic_scenarios(12, 0))
    assert [s.scenario_id for s in generated] == synthetic_bank.ids()
    for scenario in generated:
        want = scenario_to_arrays(scenario)
        got = scenario_to_arrays(synthetic_bank.load(scenario.scenario_id))
        assert want.keys() == got.keys()
        for key in want:
            assert want[key].dtype == got[key].dtype, key
            np.testing.assert_array_equal(want[key], got[key], err_msg=key)


def test_splits_follow_the_documented_hash_rule(synthetic_bank: Bank):
    manifest = json.loads((synthetic_bank.path / "manifest.json").read_text())
    for row in manifest["scenarios"]:
        u = int(hashlib.sha256(row["id"].encode()).hexdigest()[:16], 16) / 2**64
        assert row["split"] == ("test" if u < 0.2 else "train")
    assert hash_split("anything", 0.0) == "train" and hash_split("anything", 1.0) == "test"
    assert manifest["synthetic"] == {"n": 12, "seed": 0, "test_fraction": 0.2, "generator": 1}


def test_bad_arguments_are_refused(tmp_path):
    with pytest.raises(ValueError, match="layout"):
        generate_scenario("roundabout", np.random.default_rng(0), "x")
    with pytest.raises(ValueError, match="n must be"):
        build_synthetic_bank(tmp_path / "b", n=0, seed=0)
    with pytest.raises(ValueError, match="seed"):
        build_synthetic_bank(tmp_path / "b", n=1, seed=-1)
    assert not (tmp_path / "b").exists()


# ---------------------------------------------------------------------------------------------------------------
# scene invariants


def test_scenes_validate_recentred_float32(scenes):
    for sc in scenes:
        sc.validate()
        assert sc.dt == DT and sc.current_index == CURRENT_INDEX and sc.n_frames == N_FRAMES
        assert sc.offset.dtype == np.float64
        for name in ("x", "y", "yaw", "vx", "vy"):
            assert getattr(sc, name).dtype == np.float32
        assert sc.road_map.points.dtype == np.float32
        assert abs(sc.x[sc.sdc, CURRENT_INDEX]) < 1e-3 and abs(sc.y[sc.sdc, CURRENT_INDEX]) < 1e-3
        assert np.all(np.abs(sc.yaw[sc.valid]) <= np.pi + 1e-6)
        assert 7 <= sc.n_agents <= 21  # the SDC plus 6..20
        assert sc.adversary_rule == "objects_of_interest"
        assert len(set(sc.track_id.tolist())) == sc.n_agents
    assert any(np.abs(sc.offset).max() > 1e3 for sc in scenes)  # the whole scene was moved, then recentred


def test_agent_types_and_sizes_are_plausible(scenes):
    types = np.concatenate([sc.agent_type for sc in scenes])
    assert (types == AgentType.PEDESTRIAN).any()
    for sc in scenes:
        for kind, lo_l, hi_l, lo_w, hi_w in (
            (AgentType.VEHICLE, 3.8, 9.1, 1.6, 2.7),
            (AgentType.PEDESTRIAN, 0.4, 0.65, 0.4, 0.65),
            (AgentType.CYCLIST, 1.5, 2.0, 0.5, 0.9),
        ):
            sel = sc.agent_type == kind
            assert np.all((sc.length[sel] >= lo_l) & (sc.length[sel] <= hi_l))
            assert np.all((sc.width[sel] >= lo_w) & (sc.width[sel] <= hi_w))
        assert sc.agent_type[sc.sdc] == AgentType.VEHICLE and sc.agent_type[sc.adversary] == AgentType.VEHICLE
        # tracks that start late or end early, as in WOMD; a valid run is never interrupted in between
        for i in range(sc.n_agents):
            frames = np.flatnonzero(sc.valid[i])
            assert len(frames) >= 5 and np.all(np.diff(frames) == 1)
    assert any((~sc.valid).any() for sc in scenes)


def test_logged_boxes_never_overlap(scenes):
    for sc in scenes:
        box = corners(sc.x, sc.y, sc.yaw, sc.length[:, None], sc.width[:, None])  # [N, T, 4, 2]
        i, j = np.triu_indices(sc.n_agents, 1)
        both = sc.valid[i] & sc.valid[j]
        p, t = np.nonzero(both)
        hit = polygons_overlap(box[i[p], t], box[j[p], t])
        assert not hit.any(), f"{sc.scenario_id}: agents {i[p][hit][:3]} / {j[p][hit][:3]} at frames {t[hit][:3]}"


def test_sdc_and_adversary_are_valid_throughout_and_the_adversary_comes_near(scenes):
    for sc in scenes:
        assert sc.valid[sc.sdc].all() and sc.valid[sc.adversary].all()
        sdc = np.stack([sc.x[sc.sdc], sc.y[sc.sdc]], axis=1)
        adv = np.stack([sc.x[sc.adversary], sc.y[sc.adversary]], axis=1)
        closest = np.linalg.norm(adv[:, None] - sdc[None], axis=2).min()
        assert closest <= ADVERSARY_NEAR, sc.scenario_id


def test_sdc_stays_on_a_lane_and_off_the_road_edges(scenes):
    for sc in scenes:
        lanes = lane_segments(sc)
        edges = sc.road_map.segments(ROAD_EDGE_TYPES).astype(np.float64)
        assert len(edges) > 0
        sdc = np.stack([sc.x[sc.sdc], sc.y[sc.sdc]], axis=1).astype(np.float64)
        assert point_segment_distance(sdc, lanes).max() < 0.05, sc.scenario_id
        box = corners(sc.x[sc.sdc], sc.y[sc.sdc], sc.yaw[sc.sdc], sc.length[sc.sdc], sc.width[sc.sdc])
        close = edges[point_segment_distance(edges.mean(axis=1), np.stack([sdc[:-1], sdc[1:]], axis=1)) < 15.0]
        for t in range(sc.n_frames):
            near = close[np.linalg.norm(close.mean(axis=1) - sdc[t], axis=1) < 10.0]
            assert not segment_hits_polygon(near, box[t]).any(), f"{sc.scenario_id} frame {t}"


def test_every_lane_is_drivable_without_touching_an_edge(scenes):
    """Lane centrelines keep more than a car's half width (plus a margin) from every road edge."""
    for sc in scenes:
        edges = sc.road_map.segments(ROAD_EDGE_TYPES).astype(np.float64)
        dense = (edges[:, :1] + np.linspace(0, 1, 11)[None, :, None] * (edges[:, 1:] - edges[:, :1])).reshape(-1, 2)
        tree = cKDTree(dense)  # edge points every <= 0.05 m: distances to the edge polylines within 0.03 m
        for f in sc.road_map.features_of(LANE_TYPES):
            distance, _ = tree.query(sc.road_map.polyline(int(f)).astype(np.float64))
            assert distance.min() > 1.35, f"{sc.scenario_id} lane {f}: {distance.min():.2f} m from an edge"


def test_lane_links_join_end_to_start_and_neighbours_run_parallel(scenes):
    for sc in scenes:
        rm = sc.road_map
        lanes = set(rm.features_of(LANE_TYPES).tolist())
        for f in lanes:
            line = rm.polyline(f)
            step = np.linalg.norm(np.diff(line, axis=0), axis=1)
            assert np.all((step > 0.3) & (step < 0.7)), "points every ~0.5 m"
            half = rm.lane_width[rm.feature_start[f] : rm.feature_start[f + 1]]
            assert np.all((half >= 1.75) & (half <= 1.875))
            assert 5.0 <= rm.speed_limit[f] <= 20.5
            for e in rm.links("exit", f):
                assert int(e) in lanes and f in rm.links("entry", int(e))
                assert np.linalg.norm(rm.polyline(int(e))[0] - line[-1]) < 0.5
            for kind, sign in (("left", 1.0), ("right", -1.0)):
                for g in rm.links(kind, f):
                    other = rm.polyline(int(g))
                    mid = line[len(line) // 2]
                    k = int(np.argmin(np.linalg.norm(other - mid, axis=1)))
                    gap = other[k] - mid
                    assert 3.4 <= np.linalg.norm(gap) <= 3.9
                    d_self = line[min(len(line) // 2 + 1, len(line) - 1)] - line[len(line) // 2 - 1]
                    d_other = other[min(k + 1, len(other) - 1)] - other[max(k - 1, 0)]
                    angle = wrap_angle(np.arctan2(d_other[1], d_other[0]) - np.arctan2(d_self[1], d_self[0]))
                    assert abs(angle) < np.radians(5)
                    assert sign * (d_self[0] * gap[1] - d_self[1] * gap[0]) > 0, f"{kind} neighbour on the wrong side"


def test_maps_have_road_lines_crosswalks_and_lights_where_expected(scenes):
    for sc in scenes:
        rm, layout = sc.road_map, sc.source.split(":")[1]
        types = set(rm.feature_type.tolist())
        assert MapFeatureType.ROAD_EDGE_BOUNDARY in types
        assert types & {MapFeatureType.ROAD_LINE_BROKEN_SINGLE_WHITE, MapFeatureType.ROAD_LINE_SOLID_DOUBLE_YELLOW}
        if layout in ("straight", "curve", "intersection", "t_junction"):
            assert MapFeatureType.ROAD_LINE_SOLID_DOUBLE_YELLOW in types  # two-way roads
        has_crosswalk = MapFeatureType.CROSSWALK in types
        assert has_crosswalk == (layout in ("intersection", "t_junction"))
        tl = sc.traffic_lights
        if layout == "intersection":
            assert len(tl.lane) >= 12
            assert np.isin(tl.state, [LaneState.GO, LaneState.CAUTION, LaneState.STOP]).all()
            for k, lane in enumerate(tl.lane):
                assert rm.feature_type[lane] in LANE_TYPES
                np.testing.assert_allclose(tl.stop_point[k], rm.polyline(int(lane))[0], atol=1e-4)
            # straight connectors that cross at right angles are never green at the same frame
            go = tl.state == LaneState.GO
            straight = []
            for k, lane in enumerate(tl.lane):
                line = rm.polyline(int(lane)).astype(np.float64)
                chord = (line[-1] - line[0]) / np.linalg.norm(line[-1] - line[0])
                off = (line - line[0]) @ np.array([-chord[1], chord[0]])
                if np.abs(off).max() < 0.05:
                    straight.append((k, chord))
            crossing = [(a, b) for a, ca in straight for b, cb in straight if a < b and abs(ca @ cb) < 0.1]
            assert crossing
            assert not any((go[a] & go[b]).any() for a, b in crossing)
            assert go.any()
        else:
            assert len(tl.lane) == 0
        assert (MapFeatureType.STOP_SIGN in types) == (layout == "t_junction")


def test_kinematics_are_consistent(scenes):
    for sc in scenes:
        speed = np.hypot(sc.vx, sc.vy)
        for i in range(sc.n_agents):
            v = sc.valid[i]
            inner = v[:-2] & v[1:-1] & v[2:]
            fd = np.stack([sc.x[i, 2:] - sc.x[i, :-2], sc.y[i, 2:] - sc.y[i, :-2]], axis=1) / (2 * DT)
            logged = np.stack([sc.vx[i, 1:-1], sc.vy[i, 1:-1]], axis=1)
            err = np.linalg.norm(fd - logged, axis=1)[inner]
            assert err.size == 0 or err.max() < 0.6, f"{sc.scenario_id} agent {i}: {err.max():.2f} m/s"
            moving = inner & (speed[i, 1:-1] > 1.0)
            motion = np.arctan2(fd[:, 1], fd[:, 0])
            heading_err = np.abs(wrap_angle(motion - sc.yaw[i, 1:-1]))[moving]
            assert heading_err.size == 0 or heading_err.max() < 0.05
            fast = v & (speed[i] > 0.5)
            along = np.abs(wrap_angle(np.arctan2(sc.vy[i], sc.vx[i]) - sc.yaw[i]))[fast]
            assert along.size == 0 or along.max() < 1e-3
        vehicles = sc.agent_type == AgentType.VEHICLE
        assert speed[vehicles][sc.valid[vehicles]].max() < 24.0  # speed limit 20 m/s x 1.1 at most
        peds = sc.agent_type == AgentType.PEDESTRIAN
        assert np.all(speed[peds][sc.valid[peds]] < 1.7)


def test_pedestrians_walk_on_crosswalks_or_beside_the_road(scenes):
    for sc in scenes:
        lanes = lane_segments(sc)
        rm = sc.road_map
        walks = [rm.polyline(int(f)).astype(np.float64) for f in rm.features_of(np.array([MapFeatureType.CROSSWALK]))]
        for i in np.flatnonzero(sc.agent_type == AgentType.PEDESTRIAN):
            p = np.stack([sc.x[i], sc.y[i]], axis=1)[sc.valid[i]].astype(np.float64)
            off_road = point_segment_distance(p, lanes) > 1.8
            pts = corners(p[:, 0], p[:, 1], np.zeros(len(p)), 0.1, 0.1)
            on_crosswalk = np.zeros(len(p), bool)
            for w in walks:
                on_crosswalk |= polygons_overlap(pts, np.broadcast_to(w, (len(p), *w.shape)))
            assert np.all(off_road | on_crosswalk), sc.scenario_id


def test_idm_follower_stops_behind_a_parked_car_at_the_jam_gap():
    """A car approaching a parked car on a free straight lane comes to rest at IDM's jam gap s0 = 2 m."""
    from catbench.scenario.synth import roads, shapes, traffic

    m = roads._Map()
    fwd, _ = roads._road(m, shapes._line((0.0, 0.0), (300.0, 0.0)), 1, 0, 3.6, 15.0)
    rng = np.random.default_rng(0)
    parked = traffic._vehicle(m, rng, fwd[0], 40.0, static=True)
    car = traffic._vehicle(m, rng, fwd[0], 10.0)
    car.v_frac = 1.0
    s, v, alive = traffic._simulate(m, traffic._Junction.of(m), [parked, car])
    assert alive.all()
    bumper_gap = s[0] - s[1] - 0.5 * (parked.length + car.length)
    assert v[1, -1] < 0.1 and 1.9 < bumper_gap[-1] < 2.2 and bumper_gap.min() > 1.9
    assert np.all(np.diff(s[1]) >= 0) and np.ptp(s[0]) == 0
    # on its way it first accelerates freely: IDM's free-road term a_max (1 - (v / v0)^4) at the first step
    v0 = car.factor * 15.0
    expected = car.a_max * (1 - (v[1, 0] / v0) ** 4)
    gap0 = s[0, 0] - s[1, 0] - 0.5 * (parked.length + car.length)
    s_star = 2.0 + v[1, 0] * 1.5 + v[1, 0] ** 2 / (2 * np.sqrt(car.a_max * 2.0))
    expected -= car.a_max * (s_star / gap0) ** 2
    assert abs((v[1, 1] - v[1, 0]) / DT - expected) < 1e-6
