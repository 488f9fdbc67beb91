"""``python -m bench.report.claims`` (``s2c-claims``): its command line."""

from __future__ import annotations

import argparse

from bench.core.cli import report_store, shared_parser
from bench.core.experiments import SWEEP_PROFILES
from bench.report.claims.report import write_claims
from s2contact.util.cli import HelpFormatter, parse_with_plugins, refuse, refuses, writable_dir


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.report.claims",
        description="Test the paper's claims on the run records (or on its own numbers).",
        formatter_class=HelpFormatter,
        parents=[
            shared_parser(
                "seeds",
                profile={"help": "the sweep profile whose records to read"},
                out={"help": "where the records are and the report goes (results: the reference)"},
            )
        ],
    )
    ap.add_argument("--on-paper", action="store_true", help="test the claims on the published numbers instead")
    args = parse_with_plugins(ap, argv)
    if args.on_paper:
        try:
            writable_dir(args.out)
        except ValueError as err:
            refuse(ap, err, args.verbosity > 0)
    else:
        report_store(ap, args)
    write_claims(args.out, None if args.on_paper else SWEEP_PROFILES[args.profile], args.seeds)
    return 0
