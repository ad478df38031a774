"""Offscreen videos: the overview framing, the backend choice, the captions, and real clips rendered by the CLI
(the cameras' framing: `test_camera.py`).

The clips are rendered in a subprocess: MuJoCo fixes its GL backend when it is first imported, which the test
process did long before (through other tests) without `MUJOCO_GL`; the CLI must choose one itself.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from catbench.render.overlay import BORDER, Caption, FrameText, Layout, annotate
from catbench.sim import gl_backend as backend
from catbench.sim.colors import CRASH, OPPONENT
from catbench.sim.frames import RenderConfig, frame_view

SIZE = (320, 240)


def test_frame_view_puts_the_long_side_across_the_frame() -> None:
    # 100 m along 30 degrees: the long axis must run left to right (the image's up is the azimuth, so
    # azimuth = 30 + 90), centred on the midpoint; half width 50 + 12 m margin over the 4:3 aspect sets the
    # vertical extent: 2 * 62 / (4 / 3) = 93 m (the 0 + 12 m across is smaller).
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    pts = np.array([[0.0, 0.0], [100 * c, 100 * s], [50 * c, 50 * s]])
    view = frame_view(pts, RenderConfig())
    assert view.azimuth % 180 == pytest.approx(120.0)
    assert view.center == pytest.approx((50 * c, 50 * s))
    assert view.extent == pytest.approx(93.0)


def test_frame_view_of_a_point_keeps_the_margin() -> None:
    view = frame_view(np.array([[5.0, -3.0]]), RenderConfig(margin=10.0))
    assert view.center == pytest.approx((5.0, -3.0))
    assert view.extent == pytest.approx(20.0)


@pytest.mark.parametrize(
    "bad", [{"camera": "fisheye"}, {"width": 641}, {"height": 10}, {"fps": 0}, {"samples": 3}, {"min_car_px": 0}]
)
def test_render_config_rejects_bad_values(bad: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        RenderConfig(**bad).validate()


def test_configure_keeps_the_users_backend_once_it_opens_a_context(monkeypatch: pytest.MonkeyPatch) -> None:
    probed = []
    monkeypatch.setenv(backend.GL_ENV, "OSMesa")
    monkeypatch.setattr(backend, "probe", lambda name, timeout=60.0: probed.append(name))
    assert backend.configure() == "osmesa" and probed == ["osmesa"]


def test_an_unusable_users_backend_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(backend.GL_ENV, "osmesa")
    monkeypatch.setattr(backend, "probe", lambda name, timeout=60.0: "NullFunctionError: OSMesaCreateContextAttribs")
    with pytest.raises(backend.RenderBackendError, match="libosmesa6") as err:
        backend.configure()
    assert "MUJOCO_GL=osmesa" in str(err.value) and "MUJOCO_GL=egl" in str(err.value)


def test_render_stops_before_the_episode_when_the_users_backend_is_unusable(synthetic_bank, tmp_path, monkeypatch,
                                                                            capsys) -> None:  # fmt: skip
    # MUJOCO_GL=osmesa without libosmesa6 used to simulate the episode, then fail with a NullFunctionError
    # traceback: now the probe fails first, and the command exits 2 with one line naming what to install.
    from catbench.cli import main
    from catbench.render import episode

    monkeypatch.setenv(backend.GL_ENV, "osmesa")
    monkeypatch.setattr(backend, "probe", lambda name, timeout=60.0: "NullFunctionError: OSMesaCreateContextAttribs")
    monkeypatch.setattr(episode, "render_episode", lambda *a, **k: pytest.fail("the episode must not run"))
    sid = synthetic_bank.ids(None)[0]
    out = tmp_path / "a.mp4"
    assert main(["render", "--bank", str(synthetic_bank.path), "--scenario", sid, "--agent", "replay", "--out",
                 str(out)]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: MUJOCO_GL=osmesa") and "apt-get install libosmesa6" in err
    assert not out.exists()


def test_configure_refuses_when_mujoco_is_already_imported(monkeypatch: pytest.MonkeyPatch) -> None:
    import mujoco  # noqa: F401

    monkeypatch.delenv(backend.GL_ENV, raising=False)
    with pytest.raises(backend.RenderBackendError, match="imported before MUJOCO_GL"):
        backend.configure()


def test_no_working_backend_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(backend.GL_ENV, raising=False)
    monkeypatch.delitem(sys.modules, "mujoco", raising=False)
    monkeypatch.setattr(backend, "probe", lambda name, timeout=60.0: "libEGL.so.1: cannot open shared object")
    with pytest.raises(backend.RenderBackendError, match="libosmesa6") as err:
        backend.configure()
    assert "egl: libEGL.so.1" in str(err.value)
    assert backend.GL_ENV not in os.environ


def test_software_renderers_are_recognised() -> None:
    assert backend.is_software("llvmpipe (LLVM 15.0.6, 256 bits)")
    assert not backend.is_software("NVIDIA GeForce RTX 4090/PCIe/SSE2")


def test_wants_rendering() -> None:
    from catbench.cli import wants_rendering

    assert wants_rendering(["render", "--scenario", "x"])
    assert wants_rendering(["bench", "generation", "--videos", "3"])
    assert wants_rendering(["bench", "generation", "--videos=2"])
    assert not wants_rendering(["bench", "generation", "--videos", "0"])
    assert not wants_rendering(["render", "--help"])
    assert not wants_rendering(["rollout", "--agent", "idm"])


def _colour(pixels: np.ndarray, rgba, tol: int = 60) -> np.ndarray:
    want = np.array([round(255 * c) for c in rgba[:3]])
    return (np.abs(pixels.astype(int) - want) <= tol).all(axis=-1)


def _magenta(pixels: np.ndarray, tol: int = 60) -> np.ndarray:
    return _colour(pixels, CRASH, tol)


def test_captions_sit_above_and_below_the_scene() -> None:
    # 480 px high: a 14 px font, two bands of 2 * (14 + 4) + 4 = 40 px, the scene 400 px between them.
    layout = Layout(640, 480)
    assert (layout.size, layout.band, layout.viewport) == (14, 40, (640, 400))
    layout = Layout(*SIZE)
    scene = np.random.default_rng(0).integers(0, 256, (layout.scene_height, SIZE[0], 3), dtype=np.uint8)
    caption = Caption("scene | agent idm", "outcome: crash")
    plain = annotate(scene, layout, caption, 3, None, FrameText("ego 8.0 m/s"))
    crash = annotate(scene, layout, caption, 4, "CRASH at 0.4 s")
    assert plain.shape == crash.shape == (SIZE[1], SIZE[0], 3)
    assert np.array_equal(plain[layout.band : layout.band + layout.scene_height], scene)  # no text over the scene
    assert plain[: layout.band].any() and plain[-layout.band :].any()
    assert _magenta(crash[:, :BORDER]).all() and _magenta(crash[-BORDER:]).all()
    assert _magenta(crash[BORDER : layout.band - 2, -40:-BORDER]).mean() > 0.9  # the top band turns magenta
    assert not _magenta(plain[: layout.band, :BORDER]).any() and not _magenta(plain[-layout.band :, :BORDER]).any()


def test_an_opponent_outside_the_picture_gets_an_arrow_at_its_edge() -> None:
    layout = Layout(*SIZE)
    scene = np.full((layout.scene_height, SIZE[0], 3), 60, np.uint8)
    frame = annotate(scene, layout, Caption("t", "o"), 0, None, FrameText("", (-500.0, 0.5 * layout.scene_height)))
    body = frame[layout.band : layout.band + layout.scene_height]
    orange = np.argwhere(_colour(body, OPPONENT, 40))
    assert len(orange) > 20 and orange[:, 1].max() < 0.25 * SIZE[0]  # at the left edge, where the opponent is


# ---------------------------------------------------------------------- real clips (subprocess)
def _clip(bank, scenario_id: str, out, gl: str | None, *extra: str) -> tuple[list[np.ndarray], dict]:
    env = {k: v for k, v in os.environ.items() if k not in (backend.GL_ENV, "PYOPENGL_PLATFORM")}
    if gl is not None:
        env[backend.GL_ENV] = gl
    # Progress left on: stderr is a pipe here, so the bar must stay out of it.
    cmd = [
        sys.executable, "-m", "catbench", "render", "--bank", str(bank.path), "--scenario", scenario_id,
        "--agent", "replay", "--generator", "rule", "--out", str(out), "--width", str(SIZE[0]),
        "--height", str(SIZE[1]), *extra,
    ]  # fmt: skip
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"wrote {out} and {out.with_suffix('.json').name} beside it" in done.stdout  # the sidecar is named
    assert "render:" not in done.stderr and "frame/s" not in done.stderr  # no progress bar in a log file
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    w, h = meta["size"]
    frames = [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in reader]
    return frames, json.loads(out.with_suffix(".json").read_text())


def _require_backend() -> None:
    if all(backend.probe(name) is not None for name in backend.CANDIDATES):
        message = "neither EGL nor OSMesa can render here (apt-get install libegl1 libgl1-mesa-dri)"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)


def _ego_length_px(frame: np.ndarray) -> int:
    """The ego's length in pixels: the columns of the scene with at least 6 red pixels (its box; its 3 px trail
    and the pale route are not counted), the ego driving left to right."""
    layout = Layout(*SIZE)
    body = frame[layout.band : layout.band + layout.scene_height].astype(int)
    red = (body[..., 0] > 150) & (body[..., 1] < 90) & (body[..., 2] < 90)
    return int((red.sum(axis=0) >= 6).sum())


def test_render_clip_shows_the_simulated_episode(synthetic_bank, tmp_path) -> None:
    _require_backend()
    from catbench.agents import get_agent
    from catbench.bench.runner import run_episode
    from catbench.env.drive import CATDriveEnv
    from catbench.render.episode import EpisodeSpec, episode_traffic

    sid = next(s for s in synthetic_bank.ids(None) if s.endswith("straight"))
    frames, meta = _clip(synthetic_bank, sid, tmp_path / "clip.mp4", None)

    # The episode on its own, without any rendering: the clip must show this crash at this frame.
    agent = get_agent("replay")
    env = CATDriveEnv(synthetic_bank, split=None, ego_control="replay", scenario_ids=[sid])
    _, generated = episode_traffic(env, agent, synthetic_bank.load(sid), EpisodeSpec(sid, "replay", "rule", 0))
    row = run_episode(env, agent, sid, generated.seed, generated.override).row
    assert row.crashed, "the rule-based attack must crash the replayed ego in this scene"
    crash = meta["panels"][0]["crash_video_frame"]
    assert crash == row.first_crash_frame
    assert meta["panels"][0]["outcome"]["crashed_with"] == ";".join(row.crashed_with)
    assert meta["backend"] == next(name for name in backend.CANDIDATES if backend.probe(name) is None)
    assert len(frames) == meta["video_frames"] == crash + 1 + 10  # frames 0..crash, then 1 s held

    assert frames[0].shape == (SIZE[1], SIZE[0], 3)
    for frame in frames:
        assert frame.std() > 10, "a blank frame"
    # The default camera follows both cars: the opponent is in every frame, no car under 40 px (measured on
    # the ego's pixels too, within 4 px: antialiased ends, the white heading arrow's head), and the map moves
    # under the ego.
    camera = meta["panels"][0]["camera"]
    assert camera["opponent_in_view_frames"] == camera["frames"] == crash + 1 and camera["min_car_px"] >= 40
    assert min(_ego_length_px(frames[k]) for k in (0, crash // 2, crash)) >= 36
    assert np.abs(frames[crash - 5].astype(int) - frames[0].astype(int)).mean() > 2
    edge = BORDER // 2
    assert _magenta(frames[crash][:, edge]).mean() > 0.9 and _magenta(frames[-1][edge]).mean() > 0.9
    assert _magenta(frames[crash - 1][:, edge]).mean() < 0.1


def test_render_with_osmesa_when_installed(synthetic_bank, tmp_path) -> None:
    # The clip above runs with the backend the CLI chose itself (EGL where Mesa's EGL works); this one names
    # OSMesa (Debian libosmesa6), which the CLI must use as given.
    reason = backend.probe("osmesa")
    if reason is not None:
        pytest.skip(f"osmesa cannot render here: {reason}")
    sid = next(s for s in synthetic_bank.ids(None) if s.endswith("straight"))
    frames, meta = _clip(synthetic_bank, sid, tmp_path / "osmesa.mp4", "osmesa", "--camera", "chase")
    assert meta["backend"] == "osmesa"
    assert all(frame.std() > 10 for frame in frames)


def test_render_rejects_bad_input(synthetic_bank, tmp_path, monkeypatch, capsys) -> None:
    from catbench.cli import main

    monkeypatch.setenv(backend.GL_ENV, "egl")  # used as given once it opens a context (here: said to)
    monkeypatch.setattr(backend, "probe", lambda name, timeout=60.0: None)
    base = ["render", "--bank", str(synthetic_bank.path), "--agent", "replay"]
    first = synthetic_bank.ids(None)[0]
    for args, needle in (
        (["--scenario", "nope", "--out", str(tmp_path / "a.mp4")], "nope"),
        (["--scenario", first, "--out", str(tmp_path / "a.avi")], "--out"),
        (["--scenario", first, "--out", str(tmp_path / "a.mp4"), "--generator", "zzz"], "zzz"),
        (["--scenario", first, "--out", str(tmp_path / "a.mp4"), "--env", "no_such_field=1"], "no_such_field"),
        (["--scenario", first, "--out", str(tmp_path / "a.mp4"), "--agent", "nobody"], "nobody"),
    ):
        assert main(base + args) == 2
        assert needle in capsys.readouterr().err
    with pytest.raises(SystemExit) as usage:
        main(base + ["--scenario", first, "--out", str(tmp_path / "a.mp4"), "--width", "333"])
    assert usage.value.code == 2
    assert not list(tmp_path.iterdir())


def test_bench_generation_videos_show_the_judged_episodes(synthetic_bank, tmp_path) -> None:
    _require_backend()
    import csv

    out = tmp_path / "gen"
    env = {k: v for k, v in os.environ.items() if k != backend.GL_ENV}
    cmd = [
        sys.executable, "-m", "catbench", "bench", "generation", "--bank", str(synthetic_bank.path), "--agents",
        "replay", "--methods", "rule", "--limit", "1", "--out", str(out), "--videos", "1", "--no-progress",
    ]  # fmt: skip
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr  # 1 would mean a re-run that differs from episodes.csv
    rows = [r for r in csv.DictReader(open(out / "episodes.csv")) if r["final"] == "True"]
    for row in rows:
        meta = json.loads((out / "videos" / f"{row['scenario_id']}.replay.{row['method']}.json").read_text())
        assert meta["panels"][0]["crash_video_frame"] == int(row["first_crash_frame"])
    assert [r["method"] for r in rows] == ["rule"] and int(rows[0]["first_crash_frame"]) > 0


def test_the_render_command_offers_the_renderers_cameras() -> None:
    from catbench.cli import cmd_render
    from catbench.sim.frames import CAMERAS

    assert cmd_render.CAMERAS == CAMERAS


def test_render_results_reads_an_eval_folder_as_one(synthetic_bank, tmp_path, monkeypatch) -> None:
    import catbench.render.results as results

    sid = synthetic_bank.ids("test")[0]
    (tmp_path / "summary.json").write_text(json.dumps({"bank_sha256": synthetic_bank.sha256, "agent": "replay"}))
    (tmp_path / "episodes.csv").write_text(f"setting,scenario_id,seed\nlog_replay,{sid},3\nsafety_critical,{sid},3\n")
    monkeypatch.setattr(results, "render_specs", lambda bank, items, out, config, progress: (items, out))
    items, out = results.render_results(tmp_path, 5, synthetic_bank)
    assert out == tmp_path / "videos"
    assert [name for _, _, name in items] == [f"{sid}.log_replay", f"{sid}.safety_critical"]
    assert [(s.agent, s.generator, s.seed, s.seeds) for s, _, _ in items] == [("replay", None, 3, "eval"),
                                                                                ("replay", "cat1", 3, "eval")]
