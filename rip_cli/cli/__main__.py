"""``python -m rip_cli.cli``: the ``rip`` command."""

from rip_cli.cli.app import entry

entry()
