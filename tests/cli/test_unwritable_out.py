"""An --out that cannot be written is one line naming it and exit 2, before any work: `bench generation` runs no
scene, `render` renders no frame (`train`'s: tests/train/test_train_rerun.py; run's and eval's:
test_front_door.py)."""

from __future__ import annotations

import pytest

from catbench.cli import main


def _unwritable(where: str, tmp_path) -> str:
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    return str(blocker / "sub") if where == "under_a_file" else "/proc/no-such-process/out"


def _one_line_usage_error(args: list[str], out: str, capsys) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(args)
    err = capsys.readouterr().err
    assert exit_.value.code == 2
    assert err.splitlines()[-1].startswith("python -m catbench") and f"argument --out: cannot write {out!r}" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("where", ["under_a_file", "proc"])
def test_bench_generation_refuses_an_unwritable_out_before_any_scene(where, tmp_path, capsys):
    out = _unwritable(where, tmp_path)
    _one_line_usage_error(["bench", "generation", "--limit", "1", "--out", out], out, capsys)


@pytest.mark.parametrize("where", ["under_a_file", "proc"])
def test_render_refuses_an_unwritable_out_before_any_frame(where, synthetic_bank, tmp_path, monkeypatch, capsys):
    from catbench.render import episode
    from catbench.sim import gl_backend

    monkeypatch.setenv(gl_backend.GL_ENV, "egl")
    monkeypatch.setattr(gl_backend, "probe", lambda name, timeout=60.0: None)  # a backend that works
    monkeypatch.setattr(episode, "render_episode", lambda *a, **k: pytest.fail("no frame may be rendered"))
    out = _unwritable(where, tmp_path) + "/ep.mp4"
    args = ["render", "--bank", str(synthetic_bank.path), "--scenario", synthetic_bank.ids(None)[0], "--agent",
            "replay", "--out", out]  # fmt: skip
    _one_line_usage_error(args, out, capsys)


class _Bar:
    def __init__(self) -> None:
        self.n, self.postfix = 0, ""

    def update(self, n: int) -> None:
        self.n += n

    def set_postfix_str(self, text: str, refresh: bool = True) -> None:
        self.postfix = text


def test_the_render_bar_finishes_an_episode_that_ended_in_a_crash():
    from types import SimpleNamespace

    from catbench.render.episode import EPISODE_STEPS, _finish_bar

    bar = _Bar()
    bar.n = 37
    _finish_bar(bar, SimpleNamespace(frames=37, crashed=True, out_of_road=False, is_success=False))
    assert bar.n == EPISODE_STEPS == 90 and bar.postfix == "episode ended at frame 37 (crash)"
    full = _Bar()
    _finish_bar(full, SimpleNamespace(frames=90, crashed=False, out_of_road=False, is_success=False))
    assert (full.n, full.postfix) == (0, "")
