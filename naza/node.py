"""``python -m naza.node leg|plant|host|list|info ...``: one node of a distributed run, as its own process.

The same sub-commands as ``naza node`` (defined in :mod:`comms.node_cli`, joined to the simulator by
:mod:`naza.wiring`); :func:`comms.distributed.run_distributed` starts its node processes this way.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m naza.node``; returns the exit code."""
    from comms.cli import add_node_subcommands
    from comms.session import EndpointError, SessionConfigError, SessionError
    from naza.wiring import node_wiring

    parser = argparse.ArgumentParser(prog="python -m naza.node", description="Run a BIT-NAZA node.")
    add_node_subcommands(parser, node_wiring())
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (EndpointError, SessionConfigError, SessionError, ValueError) as exc:
        print(f"naza.node: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
