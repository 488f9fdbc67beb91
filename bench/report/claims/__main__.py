"""`python -m bench.report.claims`: the claims report."""

from bench.report.claims.cli import main

raise SystemExit(main())
