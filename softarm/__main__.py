"""``python -m softarm``: the ``softarm`` command."""

from softarm.orchestrator.study.cli import main

raise SystemExit(main())
