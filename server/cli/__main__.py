"""`python -m server.cli ...`: the same command line as the `handover-console` entry point."""

from server.cli import main

raise SystemExit(main())
