"""The command-line layer: the only place typer and rich are used."""

from underhand_cli.cli.app import app, main

__all__ = ["app", "main"]
