"""The ``roamfree`` command line: ``roamfree demo`` (more sub-commands follow the roadmap)."""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {"demo": "the paper's LURCH experiment, simulated: calibration, then online tracking"}
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: roamfree COMMAND [options]\n\ncommands:")
        for name, text in commands.items():
            print(f"  {name:<8}{text}")
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command == "demo":
        from .demo import main as demo_main

        return demo_main(rest)
    print(f"roamfree: unknown command '{command}' (one of: {', '.join(commands)})", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
