"""MuJoCo's box-box contacts and the separating-axis check agree on random close pairs (the issue asks >= 99.9 %)."""

import mujoco
import numpy as np

from catbench.geometry import boxes_overlap, make_boxes

PAIRS = 100_000
BATCH = 500  # pairs per model (compile time grows faster than linearly with the bodies)
DRAWS = 20  # random poses per model; sizes are drawn per model
CELL = 100.0  # metres between pairs, so that only the two boxes of a pair can touch


def _model(size_a: np.ndarray, size_b: np.ndarray) -> mujoco.MjModel:
    """One cell per pair: a mocap box (never collides with another mocap box) and a free box (collides only with
    mocap boxes through the contype/conaffinity bits), as in the simulator. Sizes are compiled in (the broadphase
    bounds and bounding-volume trees are computed from them)."""
    spec = mujoco.MjSpec()
    box = mujoco.mjtGeom.mjGEOM_BOX
    for i, (length, width) in enumerate(size_a):
        body = spec.worldbody.add_body(name=f"a{i}", mocap=True)
        body.add_geom(type=box, size=[length / 2, width / 2, 0.75], contype=0, conaffinity=1)
    for i, (length, width) in enumerate(size_b):
        body = spec.worldbody.add_body(name=f"b{i}")
        body.add_freejoint()
        body.add_geom(type=box, size=[length / 2, width / 2, 0.75], contype=1, conaffinity=0)
    return spec.compile()


def test_sat_agrees_with_mujoco_contacts():
    rng = np.random.default_rng(0)
    a_geom = np.arange(BATCH)  # geoms are created in body order: a boxes first, then b boxes
    cell = np.stack([np.arange(BATCH) % 25, np.arange(BATCH) // 25], axis=1) * CELL
    agree = 0
    positives = 0
    for batch in range(PAIRS // BATCH):
        if batch % DRAWS == 0:
            size_a = np.stack([rng.uniform(0.5, 12.0, BATCH), rng.uniform(0.4, 3.0, BATCH)], axis=1)
            size_b = np.stack([rng.uniform(0.5, 12.0, BATCH), rng.uniform(0.4, 3.0, BATCH)], axis=1)
            model = _model(size_a, size_b)
            data = mujoco.MjData(model)
        reach = 0.5 * (np.hypot(*size_a.T) + np.hypot(*size_b.T))
        r = reach * np.sqrt(rng.uniform(0, 1, BATCH))
        phi = rng.uniform(-np.pi, np.pi, BATCH)
        a_pose = np.stack([rng.uniform(-1, 1, BATCH), rng.uniform(-1, 1, BATCH), rng.uniform(-np.pi, np.pi, BATCH)], 1)
        b_pose = np.stack(
            [a_pose[:, 0] + r * np.cos(phi), a_pose[:, 1] + r * np.sin(phi), rng.uniform(-np.pi, np.pi, BATCH)], 1
        )
        data.mocap_pos[:] = np.concatenate([cell + a_pose[:, :2], np.full((BATCH, 1), 0.75)], axis=1)
        data.mocap_quat[:] = np.stack(
            [np.cos(a_pose[:, 2] / 2), 0 * a_pose[:, 2], 0 * a_pose[:, 2], np.sin(a_pose[:, 2] / 2)], 1
        )
        qpos = data.qpos.reshape(BATCH, 7)
        qpos[:, :2] = cell + b_pose[:, :2]
        qpos[:, 2] = 0.75
        qpos[:, 3] = np.cos(b_pose[:, 2] / 2)
        qpos[:, 4:6] = 0
        qpos[:, 6] = np.sin(b_pose[:, 2] / 2)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        hit = np.zeros(BATCH, bool)
        n = data.ncon
        geom = data.contact.geom[:n]
        penetrating = data.contact.dist[:n] < 0
        pair = np.where(np.isin(geom[:, 0], a_geom), geom[:, 0], geom[:, 1])
        hit[pair[penetrating]] = True
        sat = boxes_overlap(
            make_boxes(a_pose[:, 0], a_pose[:, 1], a_pose[:, 2], size_a[:, 0], size_a[:, 1]),
            make_boxes(b_pose[:, 0], b_pose[:, 1], b_pose[:, 2], size_b[:, 0], size_b[:, 1]),
        )
        agree += int(np.sum(sat == hit))
        positives += int(sat.sum())
    agreement = agree / PAIRS
    print(f"SAT vs MuJoCo: {agreement:.6f} agreement on {PAIRS} pairs ({positives / PAIRS:.3f} overlapping)")
    assert 0.3 < positives / PAIRS < 0.7  # the pairs are close: both outcomes are common
    assert agreement >= 0.999
