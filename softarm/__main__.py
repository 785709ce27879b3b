"""``python -m softarm``: the ``softarm`` command."""

from softarm.orchestrator.study.app.cli import main

raise SystemExit(main())
