"""Write the VRU block's scene list of a bank split, or a bank of the listed scenes (kept out of the repository).

    python scripts/vru_bank.py list --bank BANK --split test --out docs/vru_test_scenes.txt
    python scripts/vru_bank.py bank --bank BANK --scenes docs/vru_test_scenes.txt --out ~/.cache/catbench/banks/vru-test

The written bank holds the listed scenes as its test split and the source bank's train split (the realism figures
are measured against it).
"""

from __future__ import annotations

import argparse
import sys

from catbench.bench.vru_scenes import read_scene_list, subset_bank, vru_scene_ids
from catbench.errors import CatbenchError
from catbench.scenario.bank import Bank


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("action", choices=("list", "bank"))
    parser.add_argument("--bank", required=True, help="source bank folder")
    parser.add_argument("--split", default="test", help="split to list, and the split of the written bank")
    parser.add_argument("--scenes", default=None, help="bank: the scene list to write")
    parser.add_argument("--out", required=True, help="list: the text file; bank: the bank folder")
    parser.add_argument("--seed", type=int, default=0, help="unused: both actions are deterministic")
    args = parser.parse_args(argv)
    try:
        bank = Bank(args.bank)
        if args.action == "list":
            ids = vru_scene_ids(bank, args.split)
            header = f"# {len(ids)} {args.split} scenes of bank {bank.sha256[:12]} with a VRU that can reach the ego\n"
            with open(args.out, "w") as fh:
                fh.write(header + "".join(f"{i}\n" for i in ids))
            print(f"{args.out}: {len(ids)} of {len(bank.ids(args.split))} scenes", file=sys.stderr)
        else:
            if not args.scenes:
                parser.error("bank needs --scenes")
            out = subset_bank(bank, read_scene_list(args.scenes), args.out, args.split)
            print(f"{out}: bank sha256 {Bank(out).sha256[:12]}", file=sys.stderr)
    except (CatbenchError, OSError) as err:
        print(f"vru_bank: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
