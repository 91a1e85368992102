"""``truerail``: the command line of contracts §3.

Exit code 0 on success; on anything refused, non-zero with a one-line reason on standard error
(and then nothing in the warehouse has changed).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from cli import output

#: Exit codes. 1: the command ran but refused part of its input (ingest: a file was refused);
#: 2: the command was refused as a whole (bad arguments, unknown machine, invalid data).
EXIT_PARTIAL = 1
EXIT_REFUSED = 2


class CommandError(Exception):
    """A refusal with a one-line reason for standard error."""


def _home_parent() -> argparse.ArgumentParser:
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument(
        "--home",
        default=argparse.SUPPRESS,
        help="warehouse and model registry folder (default: $TRUERAIL_HOME, else ./.truerail)",
    )
    return parent


def build_parser() -> argparse.ArgumentParser:
    home = _home_parent()
    parser = argparse.ArgumentParser(
        prog="truerail",
        description="Metrology data pipeline and compensation service for large CNC machines.",
        parents=[home],
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("ingest", parents=[home], help="read v1 files or folders into the warehouse")
    p.add_argument("paths", nargs="+", metavar="PATH")

    p = sub.add_parser("fit", parents=[home], help="fit and register a new model version per machine")
    p.add_argument("--machine", help="one machine (default: every machine in the warehouse)")
    p.add_argument("--method", default=None, help="fitting method (default: the project's default)")

    p = sub.add_parser("diagnose", parents=[home],
                       help="residual of the current model, the effects it lacks, error before/after")
    p.add_argument("--machine", required=True)
    p.add_argument("--json", action="store_true", help="print the contracts' JSON report")
    p.add_argument("--apply", action="store_true", help="register the model with the effects as a new version")
    p.add_argument("--report", metavar="DIR", default=None, help="also write a text + PNG report into DIR")

    p = sub.add_parser("predict", parents=[home], help="the model's predicted error at given points")
    p.add_argument("--machine", required=True)
    p.add_argument("--points", required=True, help="CSV with x_mm,y_mm,z_mm[,temperature_c,condition,travel]")
    p.add_argument("--version", type=int, default=None, help="model version (default: the latest)")
    p.add_argument("--out", default=None, help="output CSV (default: standard output)")

    p = sub.add_parser("export", parents=[home], help="compensation tables for a controller")
    p.add_argument("--machine", required=True)
    p.add_argument("--format", required=True, help="csv, json or sinumerik-cec")
    p.add_argument("--out", required=True, help="folder; the tables land in a new sub-folder")
    p.add_argument("--version", type=int, default=None, help="model version (default: the latest)")
    p.add_argument("--pitch-mm", type=float, default=None, help="table pitch (default: <= 128 intervals)")
    p.add_argument("--max-correction-um", type=float, default=None,
                   help="safe limit: a larger correction refuses the export (default 1000)")

    p = sub.add_parser("sql", parents=[home], help="read-only SQL over the warehouse")
    p.add_argument("query")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--csv", action="store_true", help="header row then rows, comma-separated")
    fmt.add_argument("--json", action="store_true", help="a JSON array of objects")

    p = sub.add_parser("demo", parents=[home], help="simulated fleet in, everything out, a summary printed")
    p.add_argument("--machines", type=int, default=4, help="machines in the simulated fleet (default 4)")
    p.add_argument("--seed", type=int, default=2015, help="simulation seed (default 2015)")

    p = sub.add_parser("ui", parents=[home], help="open the Dagster UI on this warehouse (dagster dev)")
    p.add_argument("--port", type=int, default=3000)
    return parser


def _resolve_home(args: argparse.Namespace) -> str:
    from warehouse.layout import resolve_home

    return str(resolve_home(getattr(args, "home", None)))


def _refusals() -> tuple[type[BaseException], ...]:
    import duckdb

    from warehouse.registry import ModelIntegrityError

    return (ValueError, LookupError, OSError, TimeoutError, ModelIntegrityError, duckdb.Error)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    home = _resolve_home(args)
    from cli import commands

    handler = getattr(commands, f"cmd_{args.command}")
    REFUSALS = _refusals()
    try:
        return int(handler(home, args) or 0)
    except CommandError as exc:
        output.fail(str(exc))
        return EXIT_REFUSED
    except REFUSALS as exc:
        # Library refusals (bad data, unknown machine or version, missing file, SQL errors, a
        # busy or corrupted warehouse) carry their reason in the message; print it on one line.
        output.fail(exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc))
        return EXIT_REFUSED


if __name__ == "__main__":
    sys.exit(main())
