"""``python -m softarm``: the ``softarm`` command."""

from softarm.orchestrator.study.app.cli import program

program()
