"""A command's options as one frozen dataclass whose fields declare their :class:`~rip_cli.core.options.Option`.

In the core layer, so every layer's bundle derives from it: the chain's (``rip_cli/chain/``)
and those the verify core takes whole (:class:`rip_cli.verify.runs.BalanceOptions`,
:class:`rip_cli.swingup.verify.HangingOptions`).

A field made by :func:`checked` carries its spec: its default is the spec's, and the bundle
checks it once, when it is made (a refused value raises the spec's
:class:`~rip_cli.core.errors.OptionError`, which the command line prints naming the flag).
A field a core call checks only where it applies (``--frequency`` for a square wave only)
takes its default from the spec but no check, so a value the command ignores stays accepted.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from rip_cli.core.options import Option


def checked(spec: Option, default: Any = dataclasses.MISSING) -> Any:
    """A field checked by ``spec`` (``None`` is left to the core to resolve); default: the spec's."""
    return dataclasses.field(default=spec.default if default is dataclasses.MISSING else default,
                             metadata={"option": spec})


@dataclasses.dataclass(frozen=True, kw_only=True)
class Checked:
    """The base of every bundle: checks each field that declares an :class:`Option`, in field order."""

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            spec = field.metadata.get("option")
            value = getattr(self, field.name)
            if spec is not None and value is not None:
                spec.check(value)
