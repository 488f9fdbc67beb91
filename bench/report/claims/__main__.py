"""`python -m bench.report.claims`: the claims report."""

from bench.report.claims import main

raise SystemExit(main())
