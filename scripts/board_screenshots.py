"""Screenshots of the board at a laptop's and a phone's width (docs/board-1280.png, docs/board-390.png), and a
check that no table is wider than a 1280 px window, in headless Chromium (`apt-get install chromium`).

    python scripts/board_screenshots.py                       # the synthetic entries' board -> docs/
    python scripts/board_screenshots.py --root leaderboard --out /tmp/shots   # the committed board, all entries

The synthetic board is rendered into a temporary folder from the synthetic entries alone (no WOMD figure in a
committed picture). The phone has a second picture with the tables scrolled sideways: the name column stays.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
WIDTHS = {1280: 1100, 390: 844}
"""Window width -> height of the picture (a phone's first screen at 390 px)."""
PROBE = """<script>
var wide = Array.prototype.filter.call(document.querySelectorAll("div.scroll"),
  function (d) { return d.scrollWidth > d.clientWidth + 1; }).length;
document.title = "overflowing tables: " + wide;
SCROLL
</script>"""


def chromium() -> str:
    found = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if found is None:
        sys.exit("error: no chromium on PATH (apt-get install -y chromium)")
    return found


def synthetic_board(tmp: Path) -> Path:
    """The board of the synthetic entries alone, rendered with the project's command."""
    root = tmp / "board"
    shutil.copytree(REPO / "leaderboard", root, ignore=shutil.ignore_patterns("results", "cross.json"))
    for path in (root / "submissions").glob("*/*.json"):
        if not path.name.startswith("synthetic-"):
            path.unlink()
    subprocess.run([sys.executable, "-m", "catbench", "leaderboard", "render", "--root", str(root)], check=True)
    return root / "index.html"


def run(browser: str, page: Path, width: int, *args: str) -> str:
    out = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                          f"--window-size={width},{WIDTHS[width]}", *args, page.as_uri()],
                         capture_output=True, text=True, timeout=120, check=True)  # fmt: skip
    return out.stdout


def probed(page: Path, scroll: int) -> Path:
    """A copy of the page that counts its overflowing tables into its title and scrolls each table by `scroll`."""
    text = page.read_text()
    shift = f'document.querySelectorAll("div.scroll").forEach(function (d) {{ d.scrollLeft = {scroll}; }});'
    copy = page.with_name(f"probe-{scroll}.html")
    copy.write_text(text.replace("</body>", PROBE.replace("SCROLL", shift if scroll else "") + "\n</body>"))
    return copy


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=None, help="a rendered board folder (default: the synthetic one)")
    parser.add_argument("--out", type=Path, default=REPO / "docs", help="folder for the pictures (default docs/)")
    args = parser.parse_args()
    browser = chromium()
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="catbench-board-") as tmp:
        page = args.root.resolve() / "index.html" if args.root else synthetic_board(Path(tmp))
        for width, scroll, name in ((1280, 0, "board-1280.png"), (390, 0, "board-390.png"),
                                    (390, 320, "board-390-scrolled.png")):  # fmt: skip
            copy = probed(page, scroll)
            try:
                run(browser, copy, width, f"--screenshot={args.out / name}")
                title = re.search(r"<title>(.*?)</title>", run(browser, copy, width, "--dump-dom"))
            finally:
                copy.unlink()
            print(f"{args.out / name}: {width} px, {title[1] if title else 'no probe result'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
