"""The ``rip`` app: its group, its help, its commands in the order ``--help`` lists them.

Each command lives in its own module under :mod:`rip_cli.cli` (:mod:`~rip_cli.cli.simulate`,
:mod:`~rip_cli.cli.identify`, :mod:`~rip_cli.cli.linearize`, :mod:`~rip_cli.cli.design`,
:mod:`~rip_cli.cli.show`, :mod:`~rip_cli.cli.verify`, :mod:`~rip_cli.cli.sweep`,
:mod:`~rip_cli.cli.report`): its options as one typed bundle (:class:`rip_cli.cli.options.Flags`),
one core call, what it wrote, its tables. Tables are built in :mod:`rip_cli.cli.render`, output
and error plumbing is in :mod:`rip_cli.cli.output`, option text is parsed by
:mod:`rip_cli.core.checks`, options shared by several commands are in
:mod:`rip_cli.cli.options`, and every default and bound comes from :mod:`rip_cli.core.options`
and :mod:`rip_cli.core.defaults`, the same values the core uses. Exit codes (``docs/contract.md``):
0 success, 1 bad input or untrustworthy estimate (one message on stderr), 2 usage error, 3
``verify`` ran and a check failed, 130 interrupted.

Imports of the core (and so of NumPy, SciPy, pandas, python-control) happen inside the
commands, so ``rip --help`` stays fast.
"""

from __future__ import annotations

import typer
from typer.core import TyperGroup

from rip_cli.cli.design import design
from rip_cli.cli.identify import identify
from rip_cli.cli.linearize import linearize
from rip_cli.cli.report import report
from rip_cli.cli.show import show
from rip_cli.cli.simulate import simulate
from rip_cli.cli.sweep import sweep
from rip_cli.cli.verify import verify


class _RipGroup(TyperGroup):
    """rip's command group: one exit-code rule for option values, help whole at any width.

    A value click refuses while parsing (``--seed -1``, ``--seed abc``) is refused like any
    value rip's own checks refuse (``--q 1,2,3``): one ``rip: error:`` line, exit 1
    (docs/contract.md, Exit codes). Exit 2 stays for a command line that does not parse:
    an unknown command or option, a missing argument, an option without its value.
    """

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except typer.BadParameter as exc:  # click's, or the click typer carries
            import importlib

            if isinstance(exc, importlib.import_module(type(exc).__module__).MissingParameter):
                raise
            names = sorted(getattr(exc.param, "opts", None) or [], key=len)
            what = names[-1] if names else (exc.param_hint or "")
            message = " ".join(f"{what}: {exc.message}".split()) if what else exc.format_message()
            command = f" {ctx.invoked_subcommand}" if ctx.invoked_subcommand else ""
            typer.echo(f"rip: error: {message} (see rip{command} --help)", err=True)
            ctx.exit(1)

    def format_commands(self, ctx, formatter) -> None:
        # Each command's first sentence whole, wrapped to the width: click would cut it at
        # the column's width with "...".
        rows = [(name, command.get_short_help_str(limit=1000)) for name in self.list_commands(ctx)
                if (command := self.get_command(ctx, name)) is not None and not command.hidden]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


app = typer.Typer(
    cls=_RipGroup,
    name="rip",
    help=(
        "Toolchain for the rotary inverted pendulum (Furuta pendulum): simulate a rig, "
        "identify its model from encoder logs, linearize it, design state feedback and "
        "verify the loop before it touches hardware.\n\n"
        "Typical run:  rip simulate configs/qube_servo2.yaml -o log.csv && "
        "rip identify log.csv -o rho.npz && rip linearize rho.npz -o linear.npz && "
        "rip design linear.npz -o gains.npz && rip verify gains.npz --rig configs/qube_servo2.yaml --model rho.npz"
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        from rip_cli import __version__

        typer.echo(f"rip {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """rip: rotary inverted pendulum toolchain."""


# The commands, in the order --help lists them.
for _command in (simulate, identify, linearize, design, show, verify, sweep, report):
    app.command()(_command)


def entry() -> None:
    """Console-script entry point."""
    from rip_cli.cli.output import finish_streams

    try:
        app()
    finally:
        finish_streams()


if __name__ == "__main__":
    entry()
