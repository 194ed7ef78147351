"""The command line: the Typer app, option bundles, rendering and exit codes. No maths here.

Kept empty so that ``rip --help`` imports only :mod:`rip_cli.cli.app` and what it needs."""
