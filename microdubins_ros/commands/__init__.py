"""Subcommands of the ``microdubins`` CLI, one module each."""
