"""``python -m xaer`` runs the command-line tool."""

from xaer.commands import main

raise SystemExit(main())
