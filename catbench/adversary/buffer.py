"""`EgoRolloutBuffer`: the last N ego rollouts of each scenario, CAT's sample of P(Y^Ego | pi).

Per scenario id a deque of at most `maxlen` rollouts (oldest dropped first). A rollout holds the ego's frames
11..90 (x, y, yaw), its valid length L (an episode that ended early at frame 10 + L is checked only over its own
L frames) and the summed log-likelihood of the executed actions (NaN for agents without one: replay, IDM).
Rollouts shorter than `MIN_ROLLOUT_FRAMES` (1 s) are dropped, as in the authors' release
(`docs/paper_vs_release.md`); `held_rollout` keeps such a rollout for an attack instead, holding its last pose.
Saves to and loads from one `.npz` file without pickles.
"""

from __future__ import annotations

import io
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from catbench.constants import CURRENT_INDEX, N_FUTURE
from catbench.errors import CatbenchError
from catbench.io import write_atomic
from catbench.scenario.types import Scenario

MIN_ROLLOUT_FRAMES = 10
"""Rollouts with fewer future frames than this (1 s) are dropped: too short to say where the ego goes."""

DEFAULT_MAXLEN = 5
"""N, the rollouts kept per scenario (the paper's and the release's N = 5)."""

BUFFER_FORMAT = 1


@dataclass(frozen=True, eq=False)
class EgoRollout:
    """One ego rollout over frames 11..90 (F = 80).

    Attributes:
      xyyaw: [F, 3] float32 x, y, yaw; frames at and after `length` are NaN and never read.
      length: number of valid frames from frame 11 (MIN_ROLLOUT_FRAMES..F).
      log_likelihood: summed log pi(a_t | s_t) of the executed actions; NaN when the agent has no likelihood.
    """

    xyyaw: np.ndarray
    length: int
    log_likelihood: float

    @property
    def valid(self) -> np.ndarray:
        """[F] bool, frames 11..10+length."""
        return np.arange(N_FUTURE) < self.length


@dataclass(frozen=True, eq=False)
class EgoRollouts:
    """A scenario's buffered rollouts stacked (N of them, oldest first).

    Attributes:
      xyyaw: [N, F, 3] float32 (NaN past each rollout's length).
      valid: [N, F] bool.
      log_likelihood: [N] float64 (NaN where unknown).
    """

    xyyaw: np.ndarray
    valid: np.ndarray
    log_likelihood: np.ndarray

    def __len__(self) -> int:
        return int(self.xyyaw.shape[0])


def make_rollout(xyyaw: np.ndarray, log_likelihood: float | None = None) -> EgoRollout | None:
    """An `EgoRollout` from [L, 3] x, y, yaw of frames 11..10+L (L <= 80), or None when L < MIN_ROLLOUT_FRAMES.

    Trailing non-finite rows count as missing (the rollout is cut at the first of them).
    """
    arr = np.asarray(xyyaw, dtype=np.float32)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] > N_FUTURE:
        raise CatbenchError(f"ego rollout: xyyaw must be [L <= {N_FUTURE}, 3], got {arr.shape}")
    finite = np.all(np.isfinite(arr), axis=1)
    length = int(np.argmin(finite)) if not finite.all() else arr.shape[0]
    if length < MIN_ROLLOUT_FRAMES:
        return None
    out = np.full((N_FUTURE, 3), np.nan, np.float32)
    out[:length] = arr[:length]
    ll = float("nan") if log_likelihood is None else float(log_likelihood)
    return EgoRollout(xyyaw=out, length=length, log_likelihood=ll)


def held_rollout(ego_trajectory: np.ndarray, log_likelihood: float | None = None) -> tuple[EgoRollout, int]:
    """(rollout, driven frames) of an env episode's trajectory ([T, 3] of frames 0..T-1, T >= 1), never dropped.

    An episode that ended within 1 s of frame 10 (a crash or leaving the road at frame 10 + L, L < MIN_ROLLOUT_FRAMES;
    L = 0 when it ended at or before frame 10) is held at its last pose up to MIN_ROLLOUT_FRAMES: the ego stood where
    it stopped, and the attack is checked over the shortest span the buffer keeps, not over the logged path
    (`catbench.bench.evaluate`'s short-rollout rule).
    """
    traj = np.asarray(ego_trajectory, np.float32)
    if traj.ndim != 2 or traj.shape[1] != 3 or traj.shape[0] < 1 or not np.all(np.isfinite(traj[0])):
        raise CatbenchError(f"ego rollout: trajectory must be [T >= 1, 3] from a finite pose, got {traj.shape}")
    future = traj[CURRENT_INDEX + 1 : CURRENT_INDEX + 1 + N_FUTURE]
    finite = np.all(np.isfinite(future), axis=1)
    driven = int(np.argmin(finite)) if not finite.all() else future.shape[0]
    if driven < MIN_ROLLOUT_FRAMES:
        before = traj[: CURRENT_INDEX + 1 + driven]
        last = before[np.all(np.isfinite(before), axis=1)][-1]
        future = np.concatenate([future[:driven], np.repeat(last[None], MIN_ROLLOUT_FRAMES - driven, axis=0)])
    rollout = make_rollout(future[: max(driven, MIN_ROLLOUT_FRAMES)], log_likelihood)
    if rollout is None:  # unreachable: the held rows are finite
        raise CatbenchError("ego rollout: could not hold a short rollout")
    return rollout, driven


def logged_ego_rollout(scenario: Scenario) -> EgoRollout | None:
    """The logged SDC path over frames 11..90 (its valid prefix), with no likelihood."""
    future = slice(CURRENT_INDEX + 1, CURRENT_INDEX + 1 + N_FUTURE)
    sdc = scenario.sdc
    xyyaw = np.stack([scenario.x[sdc, future], scenario.y[sdc, future], scenario.yaw[sdc, future]], axis=-1)
    valid = scenario.valid[sdc, future]
    length = int(np.argmin(valid)) if not valid.all() else valid.shape[0]
    return make_rollout(xyyaw[:length])


def latest_or_logged(scenario: Scenario, ego_buffer: EgoRolloutBuffer | None) -> tuple[EgoRollout | None, str]:
    """(the rollout a one-shot generator attacks, its source): the buffer's latest for the scene ("buffer"), else the
    logged SDC path ("log"; None where it has no valid future)."""
    latest = ego_buffer.latest(scenario.scenario_id) if ego_buffer is not None else None
    if latest is not None:
        return latest, "buffer"
    return logged_ego_rollout(scenario), "log"


class EgoRolloutBuffer:
    """Per scenario id, a deque of the last `maxlen` ego rollouts."""

    def __init__(self, maxlen: int = DEFAULT_MAXLEN):
        if maxlen < 1:
            raise ValueError(f"EgoRolloutBuffer: maxlen must be >= 1, got {maxlen}")
        self.maxlen = int(maxlen)
        self._store: dict[str, deque[EgoRollout]] = {}

    def __contains__(self, scenario_id: str) -> bool:
        return bool(self._store.get(scenario_id))

    def __len__(self) -> int:
        """Number of scenarios with at least one rollout."""
        return sum(1 for d in self._store.values() if d)

    def scenario_ids(self) -> list[str]:
        return sorted(k for k, d in self._store.items() if d)

    def count(self, scenario_id: str) -> int:
        return len(self._store.get(scenario_id, ()))

    def add(self, scenario_id: str, xyyaw: np.ndarray, log_likelihood: float | None = None) -> bool:
        """Append a rollout ([L, 3] of frames 11..10+L); return False when it was dropped for being too short."""
        rollout = make_rollout(xyyaw, log_likelihood)
        if rollout is None:
            return False
        self.add_rollout(scenario_id, rollout)
        return True

    def add_rollout(self, scenario_id: str, rollout: EgoRollout) -> None:
        self._store.setdefault(scenario_id, deque(maxlen=self.maxlen)).append(rollout)

    def add_episode(self, scenario_id: str, ego_trajectory: np.ndarray, log_likelihood: float | None = None) -> bool:
        """Append an env episode's driven trajectory ([T, 3] x, y, yaw of frames 0..T-1): frames 11.. are kept."""
        traj = np.asarray(ego_trajectory)
        return self.add(scenario_id, traj[CURRENT_INDEX + 1 : CURRENT_INDEX + 1 + N_FUTURE], log_likelihood)

    def seed_with_log(self, scenario: Scenario, copies: int = 1) -> bool:
        """Start a scenario's deque with the logged SDC path (`copies` times; the release uses N copies).

        Returns False (and adds nothing) when the logged path has fewer than MIN_ROLLOUT_FRAMES valid frames.
        """
        rollout = logged_ego_rollout(scenario)
        if rollout is None:
            return False
        for _ in range(copies):
            self.add_rollout(scenario.scenario_id, rollout)
        return True

    def latest(self, scenario_id: str) -> EgoRollout | None:
        d = self._store.get(scenario_id)
        return d[-1] if d else None

    def rollouts(self, scenario_id: str, n: int | None = None) -> EgoRollouts:
        """The scenario's last `n` (default all) rollouts stacked, oldest first; empty arrays when none."""
        items = list(self._store.get(scenario_id, ()))
        if n is not None:
            items = items[-n:] if n > 0 else []
        if not items:
            return EgoRollouts(
                xyyaw=np.zeros((0, N_FUTURE, 3), np.float32),
                valid=np.zeros((0, N_FUTURE), np.bool_),
                log_likelihood=np.zeros(0, np.float64),
            )
        return EgoRollouts(
            xyyaw=np.stack([r.xyyaw for r in items]),
            valid=np.stack([r.valid for r in items]),
            log_likelihood=np.array([r.log_likelihood for r in items], np.float64),
        )

    def save(self, path: str | Path) -> Path:
        """Write the buffer to one `.npz` (no pickles), atomically."""
        path = Path(path)
        ids, xyyaw, length, ll = [], [], [], []
        for sid in sorted(self._store):
            for r in self._store[sid]:
                ids.append(sid)
                xyyaw.append(r.xyyaw)
                length.append(r.length)
                ll.append(r.log_likelihood)
        arrays = {
            "format": np.array(BUFFER_FORMAT, np.int32),
            "maxlen": np.array(self.maxlen, np.int64),
            "scenario_id": np.array(ids, dtype=np.str_) if ids else np.zeros(0, "<U1"),
            "xyyaw": np.stack(xyyaw) if xyyaw else np.zeros((0, N_FUTURE, 3), np.float32),
            "length": np.array(length, np.int64),
            "log_likelihood": np.array(ll, np.float64),
        }
        blob = io.BytesIO()
        np.savez(blob, **arrays)
        return write_atomic(path, blob.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> EgoRolloutBuffer:
        """Read a buffer written by `save`; a malformed file raises `CatbenchError` naming it and the field."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError) as err:
            raise CatbenchError(f"{path}: not a readable ego buffer ({err})") from None
        for key in ("format", "maxlen", "scenario_id", "xyyaw", "length", "log_likelihood"):
            if key not in arrays:
                raise CatbenchError(f"{path}: ego buffer lacks field {key!r}")
        if int(arrays["format"]) != BUFFER_FORMAT:
            raise CatbenchError(f"{path}: ego buffer format {int(arrays['format'])}, expected {BUFFER_FORMAT}")
        n = arrays["scenario_id"].shape[0]
        if arrays["xyyaw"].shape != (n, N_FUTURE, 3) or arrays["length"].shape != (n,):
            raise CatbenchError(f"{path}: field 'xyyaw' / 'length' shape does not match 'scenario_id'")
        buf = cls(int(arrays["maxlen"]))
        for sid, xyyaw, length, ll in zip(
            arrays["scenario_id"], arrays["xyyaw"], arrays["length"], arrays["log_likelihood"], strict=True
        ):
            if not MIN_ROLLOUT_FRAMES <= int(length) <= N_FUTURE:
                raise CatbenchError(f"{path}: field 'length' out of range for {sid}")
            buf.add_rollout(str(sid), EgoRollout(xyyaw.astype(np.float32), int(length), float(ll)))
        return buf
