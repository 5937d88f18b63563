"""``naza certs``: a robot's CA and its node certificates (``init``, ``issue``, ``show``) for ``--secure``.

Register it in ``naza/cli.py`` with :func:`add_certs_parser`; the certificates themselves are made
by :mod:`comms.certs`.
"""

from __future__ import annotations

import argparse

from comms.args import HelpFormatter, positive_float
from comms.cli_support import print_line
from comms.keys import DEFAULT_ROBOT

_FMT = HelpFormatter


def add_certs_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``naza certs`` (``init``, ``issue``, ``show``)."""
    from comms.certs import DEFAULT_CA_DAYS, DEFAULT_NODE_DAYS, ROLES

    p = sub.add_parser(
        "certs", formatter_class=_FMT, help="create a robot's CA and its node certificates (for --secure)",
        description="Certificates for `--secure DIR`: a CA per robot (`init`), then one certificate per node "
        "(`issue`): the name is the role's (host, plant, leg<i> or legs<a>-<b>; any other name for a monitor), "
        "because the access rules match it. Keys are EC P-256, mode 0600, never printed. Copy ca.crt and a "
        "node's .crt and .key to the machine that runs it; ca.key stays where certificates are issued.",
    )
    csub = p.add_subparsers(dest="certs_command", required=True, metavar="CERTS_COMMAND")
    init = csub.add_parser("init", formatter_class=_FMT, help="create the robot's CA in DIR")
    init.add_argument("dir", metavar="DIR", help="certificate directory (created with mode 0700)")
    init.add_argument("--robot", default=DEFAULT_ROBOT, help="robot name (in the CA's name)")
    init.add_argument("--days", type=positive_float, default=DEFAULT_CA_DAYS, help="validity (days)")
    init.add_argument("--force", action="store_true", help="replace an existing CA (its certificates stop working)")
    init.set_defaults(func=main_certs_init)
    issue = csub.add_parser("issue", formatter_class=_FMT, help="issue a node certificate signed by DIR's CA")
    issue.add_argument("dir", metavar="DIR", help="certificate directory holding the CA")
    issue.add_argument("name", metavar="NAME", help="node name: host, plant, leg<i>, legs<a>-<b>, or a monitor's")
    issue.add_argument("--role", choices=ROLES, required=True, help="what the node may do (docs/comms.md)")
    issue.add_argument("--host", action="append", default=[], metavar="HOST",
                       help="a DNS name or IP address the node is reached at, repeatable (by default only "
                       "127.0.0.1 and localhost, which are always in)")
    issue.add_argument("--days", type=positive_float, default=DEFAULT_NODE_DAYS, help="validity (days)")
    issue.add_argument("--force", action="store_true", help="replace an existing certificate of that name")
    issue.set_defaults(func=main_certs_issue)
    show = csub.add_parser("show", formatter_class=_FMT, help="list DIR's certificates (no key is read)")
    show.add_argument("dir", metavar="DIR", help="certificate directory")
    show.add_argument("--json", action="store_true", help="print a JSON list")
    show.set_defaults(func=main_certs_show)


def main_certs_init(args: argparse.Namespace) -> int:
    """Run ``naza certs init DIR``; returns the exit code."""
    from comms.certs import init_ca

    made = init_ca(args.dir, args.robot, args.days, overwrite=args.force)
    print(f"CA {made.name}: {made.cert_path} (until {made.not_after:%Y-%m-%d}), key {made.key_path} (mode 0600; "
          f"keep it on this machine)\nsha256 {made.fingerprint}", flush=True)
    return 0


def main_certs_issue(args: argparse.Namespace) -> int:
    """Run ``naza certs issue DIR NAME --role ROLE``; returns the exit code."""
    from comms.certs import issue

    made = issue(args.dir, args.name, args.role, args.host, args.days, overwrite=args.force)
    print(f"{made.role} {made.name}: {made.cert_path}, key {made.key_path} (mode 0600), until "
          f"{made.not_after:%Y-%m-%d}, names {', '.join(made.sans)}\nsha256 {made.fingerprint}", flush=True)
    return 0


def main_certs_show(args: argparse.Namespace) -> int:
    """Run ``naza certs show DIR``; returns the exit code."""
    from pathlib import Path

    from comms.certs import describe

    if not Path(args.dir).is_dir():
        raise ValueError(f"{args.dir}: no such directory")
    rows = describe(args.dir)
    if args.json:
        print_line(rows)
        return 0
    for r in rows:
        print(f"{r['file']:16s} {r['role']:8s} {r['name']:28s} until {str(r['not_after'])[:10]}  "
              f"key {r['key']}  {', '.join(map(str, r['sans']))}", flush=True)
    if not rows:
        print(f"no certificate in {args.dir}", flush=True)
    return 0


__all__ = ["add_certs_parser", "main_certs_init", "main_certs_issue", "main_certs_show"]
