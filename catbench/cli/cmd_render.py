"""`python -m catbench render`: one episode to an offscreen-rendered video.

    python -m catbench render --bank BANK --scenario ID --agent A [--generator G]
        [--camera topdown|chase|overview] [--side-by-side] --out FILE.mp4 [--seed S]

The episode is the one `bench generation --seed S` runs for that scene, agent and method (G: raw, rule, m2i,
strive, cat1, cat5, ... or a generator name; none: the logged traffic). Cameras: topdown (default) follows the ego
and the opponent, cars at least 40 px long; chase rides behind the ego and turns round to keep the opponent in
view; overview is the fixed view of the whole episode. Writes FILE.mp4 (or .gif) and FILE.json (outcome, framing,
timings, provenance). A MUJOCO_GL you set is used once it opens a context (else: exit 2 with what to install);
otherwise egl, then osmesa, is chosen before mujoco loads.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from catbench.cli.common import add_bank, add_seed, out_file

CAMERAS = ("topdown", "chase", "overview")
"""`catbench.sim.frames.CAMERAS`, named here so that `--help` needs no MuJoCo."""


def _pixels(low: int):
    """An argparse type: an even number of pixels in [low, 4096] (H.264 with yuv420p needs even sizes)."""

    def parse(text: str) -> int:
        value = int(text)
        if value < low or value > 4096 or value % 2:
            raise argparse.ArgumentTypeError(f"expected an even number of pixels in [{low}, 4096], got {text}")
        return value

    return parse


def _video_file(text: str) -> Path:
    """A video path whose folder can be created and written, checked before any frame is rendered."""
    return Path(out_file(text))


def register(subparsers: argparse._SubParsersAction) -> None:
    from catbench.cli.bench_generation import _env_change

    parser = subparsers.add_parser(
        "render", help="render one episode offscreen to an mp4", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    add_bank(parser)
    add_seed(parser)
    parser.add_argument("--scenario", required=True, help="scenario id in the bank")
    parser.add_argument("--agent", required=True, help="agent name (replay, idm, pretrained, ...) or a policy .zip")
    parser.add_argument("--generator", default=None, help="benchmark method or generator (default: logged traffic)")
    parser.add_argument(
        "--camera", choices=CAMERAS, default="topdown",
        help="topdown (follows ego and opponent; default), chase (turns to keep the opponent in view), overview",
    )  # fmt: skip
    parser.add_argument("--side-by-side", action="store_true", help="the logged episode left, the generated right")
    parser.add_argument(
        "--out", type=_video_file, required=True, help="the video file (.mp4, or .gif); FILE.json is written beside it"
    )
    parser.add_argument("--width", type=_pixels(64), default=640, help="pixels per panel (default 640)")
    parser.add_argument("--height", type=_pixels(160), default=480, help="pixels, captions included (default 480)")
    parser.add_argument(
        "--env", type=_env_change, action="append", default=[], metavar="KEY=VALUE",
        help="change the env config as in bench generation (repeatable)",
    )  # fmt: skip
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from catbench.render.episode import EpisodeSpec, render_episode
    from catbench.render.video import VIDEO_SUFFIXES
    from catbench.scenario.default import resolve_bank
    from catbench.sim.frames import RenderConfig
    from catbench.sim.gl_backend import RenderBackendError

    if args.out.suffix.lower() not in VIDEO_SUFFIXES:
        print(f"error: --out must end in {' or '.join(VIDEO_SUFFIXES)}, got {args.out}", file=sys.stderr)
        return 2
    resolved = resolve_bank(args.bank)
    resolved.bank.entry(args.scenario)  # an unknown id is a CatbenchError naming it (exit 2)
    spec = EpisodeSpec(args.scenario, args.agent, args.generator, args.seed, dict(args.env))
    config = RenderConfig(width=args.width, height=args.height, camera=args.camera)
    try:
        result = render_episode(
            resolved.bank, spec, args.out, config, side=args.side_by_side, progress=not args.no_progress
        )
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except RenderBackendError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for label, row in zip(("logged", "generated"), result.rows, strict=False) if args.side_by_side else []:
        print(f"{label}: crash frame {row.first_crash_frame}, route {row.route_completion:.2f}")
    print(
        f"wrote {result.path} and {result.path.with_suffix('.json').name} beside it (outcome, framing, provenance; "
        f"{result.video_frames} frames; {result.episode_frames} rendered in "
        f"{result.render_s:.1f} s = {result.render_fps:.0f} fps, encoded in {result.encode_s:.1f} s; "
        f"{result.backend}: {result.gl_renderer})"
    )
    return 0
