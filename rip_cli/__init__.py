"""rip: a toolchain for the rotary inverted pendulum (Furuta pendulum).

The core modules (``rig``, ``model``, ``simulate``, ``differentiate``, ``identify``,
``linearize``, ``design``, ``verify``, ``artefacts``) never print; they raise the
exceptions of :mod:`rip_cli.errors`, which the command-line layer (:mod:`rip_cli.cli`)
maps to exit codes.
"""

__version__ = "0.1.0"
