"""The ``underhand`` console script (and ``python -m underhand_cli``).

For ``underhand batch`` on local worker processes it starts the workers' server before the
CLI loads (:func:`underhand_cli.workers.start_early`), then runs the CLI.
"""

from __future__ import annotations

import sys


def main() -> None:
    """Console-script entry point."""
    from underhand_cli.workers import start_early

    start_early(sys.argv[1:])
    from underhand_cli.cli import main as cli_main

    cli_main()


if __name__ == "__main__":
    main()
