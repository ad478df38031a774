"""`python -m catbench train`: train a TD3 driving policy with a training pipeline (see `catbench.train`)."""

from __future__ import annotations

import argparse
import sys

from catbench.cli.common import add_bank, add_seed, print_json
from catbench.scenario.default import resolve_bank
from catbench.scenario.types import ScenarioError
from catbench.train.config import LOOP_PRESETS, default_config
from catbench.train.pipelines import get_pipeline, pipeline_names


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train",
        help="train a TD3 policy on the bank's train split (writes OUT/policy.zip and OUT/metadata.json)",
        description="TD3 with the paper's hyper-parameters (catbench.train.config). Checkpoints go to "
        "OUT/checkpoints; --resume continues from the latest one.",
    )
    parser.add_argument(
        "--pipeline",
        default="replay",
        choices=pipeline_names(),
        help="what traffic the training episodes meet: "
        + "; ".join(f"{n}: {get_pipeline(n).description}" for n in pipeline_names()),
    )
    add_bank(parser)
    parser.add_argument("--steps", type=int, required=True, help="env steps to train in all (the paper: 1e6)")
    add_seed(parser)
    parser.add_argument("--out", required=True, help="output folder (policy, metadata, episode log, checkpoints)")
    parser.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in OUT")
    parser.add_argument(
        "--warmup",
        type=int,
        default=None,
        help=f"random warm-up steps (default {default_config().learning_starts}, or steps // 10 for runs shorter "
        f"than {10 * default_config().learning_starts})",
    )
    parser.add_argument(
        "--checkpoint-every", type=int, default=25_000, help="env steps between checkpoints (0: at the end only)"
    )
    parser.add_argument(
        "--time-limit",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop cleanly after this long (policy and checkpoint written, steps actually run recorded)",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads (fixed, for repeatable runs)")
    parser.add_argument(
        "--loop", choices=sorted(LOOP_PRESETS), default="paper",
        help="training loop: paper (default: a crash ends the episode, no arrival bonus, time-outs bootstrapped) "
        "or release (the authors' code: crashes train on, +10 on arrival, time-outs terminal)",
    )  # fmt: skip
    parser.add_argument("--update", choices=("lean", "sb3"), default="lean", help="TD3 update path (default lean)")
    parser.add_argument(
        "--pipeline-option", action="append", default=[], metavar="KEY=VALUE",
        help="a pipeline option, e.g. ego_weighting=policy for closed_loop (repeatable)",
    )  # fmt: skip
    parser.add_argument(
        "--device",
        default="cpu",
        help="where the TD3 update runs: cpu (default), cuda or cuda:N (the env stays on the CPU)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def command_line(args: argparse.Namespace) -> list[str]:
    """The command, rebuilt from the parsed arguments (so that it is exact however `main` was called)."""
    command = ["python", "-m", "catbench", "train", "--pipeline", args.pipeline]
    if args.bank is not None:
        command += ["--bank", str(args.bank)]
    command += ["--steps", str(args.steps), "--seed", str(args.seed), "--out", str(args.out)]
    if args.warmup is not None:
        command += ["--warmup", str(args.warmup)]
    command += ["--checkpoint-every", str(args.checkpoint_every), "--threads", str(args.threads)]
    if args.loop != "paper" or args.update != "lean":
        command += ["--loop", args.loop, "--update", args.update]
    for option in args.pipeline_option:
        command += ["--pipeline-option", option]
    if args.time_limit is not None:
        command += ["--time-limit", str(args.time_limit)]
    if args.device != "cpu":
        command += ["--device", args.device]
    return command + (["--resume"] if args.resume else [])


def pipeline_options(items: list[str]) -> dict[str, str]:
    """KEY=VALUE items as a dict; a malformed one raises naming the argument."""
    options = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ScenarioError(f"--pipeline-option: expected KEY=VALUE, got {item!r}")
        options[key] = value
    return options


def run(args: argparse.Namespace) -> int:
    from catbench.train.td3 import resolve_device, train

    resolve_device(args.device)  # before the bank is read
    resolved = resolve_bank(args.bank)
    print(f"training on {resolved.describe()}", file=sys.stderr)
    result = train(
        resolved.bank,
        steps=args.steps,
        seed=args.seed,
        out=args.out,
        pipeline=args.pipeline,
        resume=args.resume,
        config=default_config().for_steps(args.steps, learning_starts=args.warmup),
        checkpoint_every=args.checkpoint_every,
        threads=args.threads,
        progress_bar=not args.no_progress,
        command=command_line(args),
        time_limit_s=args.time_limit,
        loop=LOOP_PRESETS[args.loop],
        update=args.update,
        pipeline_options=pipeline_options(args.pipeline_option),
        device=args.device,
    )
    meta = result.metadata
    print_json({k: meta[k] for k in ("steps", "seed", "wall_s", "steps_per_s", "episodes", "last_100_episodes")})
    print(f"wrote {result.policy_path}", file=sys.stderr)
    return 0
