"""``python -m dampstab`` runs the command-line interface."""

from dampstab.cli import main

raise SystemExit(main())
