"""`python -m catbench train`: train a TD3 driving policy with a training pipeline (see `catbench.train`).

A rerun never loses a run: into an OUT that holds one, the same command resumes it from its latest checkpoint (as
the Ctrl-C message says); a command whose run settings differ from those OUT's `metadata.json` records is refused,
naming `--resume` (continue that run anyway, e.g. to more steps) and `--fresh` (remove it and start over). Only
`--fresh` removes an earlier run's files.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from catbench.cli.common import add_bank, add_seed, out_folder, print_json
from catbench.errors import CatbenchError
from catbench.scenario.default import resolve_bank
from catbench.train.config import LOOP_PRESETS, default_config
from catbench.train.pipelines import get_pipeline, pipeline_names


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train",
        help="train a TD3 policy on the bank's train split (writes OUT/policy.zip and OUT/metadata.json)",
        description="TD3 with the paper's hyper-parameters (catbench.train.config). Checkpoints go to "
        "OUT/checkpoints; the same command again resumes the run in OUT from the latest one, other settings are "
        "refused (--resume continues anyway, --fresh starts over).",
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
    parser.add_argument(
        "--out", type=out_folder, required=True, help="output folder (policy, metadata, episode log, checkpoints)"
    )
    rerun = parser.add_mutually_exclusive_group()
    rerun.add_argument(
        "--resume", action="store_true",
        help="continue from the latest checkpoint in OUT even when its run had other settings (the same command "
        "resumes without it)",
    )  # fmt: skip
    rerun.add_argument("--fresh", action="store_true", help="remove the run already in OUT and start over")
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
            raise CatbenchError(f"--pipeline-option: expected KEY=VALUE, got {item!r}")
        options[key] = value
    return options


RUN_FILES = ("policy.zip", "metadata.json", "episodes.csv")
"""What `catbench.train.td3.train` writes in OUT besides `checkpoints/step_*`."""


def earlier_run(out: Path) -> list[Path]:
    """The files of a run already in `out` (what `--fresh` removes)."""
    checkpoints = sorted((out / "checkpoints").glob("step_*")) if (out / "checkpoints").is_dir() else []
    return [out / name for name in RUN_FILES if (out / name).is_file()] + checkpoints


def _settings(args: argparse.Namespace, bank_sha256: str) -> dict:
    """The settings that make a run what it is, keyed as in `metadata.json`."""
    return {
        "pipeline": args.pipeline, "seed": args.seed, "steps_requested": args.steps, "bank": bank_sha256,
        "loop": LOOP_PRESETS[args.loop].to_dict(), "update": args.update,
    }  # fmt: skip


def _recorded_settings(out: Path) -> dict | None:
    """The settings of the run `out/metadata.json` records; None when there is none or it cannot be read."""
    try:
        meta = json.loads((out / "metadata.json").read_text())
        return {**{k: meta.get(k) for k in ("pipeline", "seed", "steps_requested", "loop", "update")},
                "bank": meta["bank"]["sha256"]}  # fmt: skip
    except (OSError, ValueError, KeyError, TypeError):
        return None


def rerun_resumes(args: argparse.Namespace, bank_sha256: str) -> bool:
    """Whether this invocation resumes the run in OUT; with `--fresh` that run's files are removed first. A run
    with other settings, or files without a checkpoint, is refused (CatbenchError): nothing is deleted unasked."""
    out = Path(args.out)
    files = earlier_run(out)
    if args.fresh:
        for path in files:
            path.unlink()
        if files:
            print(f"--fresh: removed the earlier run in {out} ({len(files)} files)", file=sys.stderr)
        return False
    if args.resume or not files:
        return args.resume
    if not any(p.parent.name == "checkpoints" and p.suffix == ".json" for p in files):
        names = ", ".join(p.name for p in files)
        raise CatbenchError(f"{out} holds an earlier run's files ({names}) but no checkpoint to resume; pass "
                            "--fresh to remove them and start over, or choose another --out")  # fmt: skip
    recorded, wanted = _recorded_settings(out), _settings(args, bank_sha256)
    if recorded is not None and recorded != wanted:
        differ = ", ".join(f"{k} {recorded[k]!r} (now {wanted[k]!r})" for k in wanted if recorded[k] != wanted[k])
        raise CatbenchError(f"{out} holds a run with other settings: {differ}; pass --resume to continue it "
                            "anyway, or --fresh to remove it and start over")  # fmt: skip
    print(f"{out} holds this run: resuming it (--fresh starts over)", file=sys.stderr)
    return True


def run(args: argparse.Namespace) -> int:
    from catbench.train.td3 import resolve_device, train

    resolve_device(args.device)  # before the bank is read
    resolved = resolve_bank(args.bank)
    resume = rerun_resumes(args, resolved.bank.sha256)
    print(f"training on {resolved.describe()}", file=sys.stderr)
    result = train(
        resolved.bank,
        steps=args.steps,
        seed=args.seed,
        out=args.out,
        pipeline=args.pipeline,
        resume=resume,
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
