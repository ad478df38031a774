"""`python -m catbench` and the `catbench` script: pin the kernels for the command (`catbench.kernels`), then run it.

The pinning comes before anything imports numpy or torch, so it lives here, above every stage."""

import sys

from catbench.kernels import pin_for_command


def main() -> int:
    pin_for_command(sys.argv[1:])
    from catbench.cli import main as cli_main

    return cli_main()


if __name__ == "__main__":
    raise SystemExit(main())
