"""rip: a toolchain for the rotary inverted pendulum (Furuta pendulum).

Packages by layer, each importing only the ones below it (``pyproject.toml``,
``[tool.importlinter]``): ``core`` < ``artefacts`` < ``plant`` < ``loop`` < ``identify`` |
``control`` < ``verify`` < ``swingup`` < ``report`` < ``chain`` < ``cli``. The core never
prints; it raises the exceptions of :mod:`rip_cli.core.errors`, which the command line
(:mod:`rip_cli.cli`) maps to exit codes.
"""

__version__ = "0.1.0"
