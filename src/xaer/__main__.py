"""``python -m xaer`` runs the command-line tool."""

from xaer.cli import main

raise SystemExit(main())
