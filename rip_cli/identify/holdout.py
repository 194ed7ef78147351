"""Held-out experiments inside the fitted logs (``rip identify --hold-out``; docs/contract.md,
"rip identify", "Held out inside the logs").

A user with one file of many trajectories, or one folder of runs, keeps some of them out of
the fit with one option: ``every:K`` holds out the K-th, 2K-th, … experiment in reading
order (files sorted as read, experiments in file order), ``NAME[,NAME…]`` the experiments a
name picks (a log as given, its file name with or without its extensions, or a key of
``--segment-col``). identify fits the rest and scores those, as ``--validate`` scores its
logs (open loop, or by closed-loop replay under ``--controller``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from rip_cli.core.errors import InputError

#: The option, as messages name it.
OPTION = "--hold-out"


@dataclass(frozen=True)
class HoldOut:
    """Which experiments of the fitted logs are held out.

    Attributes
    ----------
    every : int or None
        Hold out every ``every``-th experiment (the ``every``-th, ``2 every``-th, …).
    names : tuple of str
        Or the experiments these names pick.
    """

    every: int | None = None
    names: tuple = ()

    @classmethod
    def parse(cls, text: str) -> "HoldOut":
        """``every:K`` (K ≥ 2) or ``NAME[,NAME…]``; anything else is an :class:`InputError`."""
        text = str(text).strip()
        if text.lower().startswith("every:"):
            count = text.split(":", 1)[1].strip()
            if not count.isdigit() or int(count) < 2:
                raise InputError(f"{OPTION} every:K needs a whole K of at least 2 (every K-th experiment held out), "
                                 f"got {text!r}")
            return cls(every=int(count))
        names = tuple(name.strip() for name in text.split(",") if name.strip())
        if not names:
            raise InputError(f"{OPTION} takes every:K or the names of experiments (NAME,NAME…), got {text!r}")
        return cls(names=names)

    def describe(self) -> str:
        return f"every:{self.every}" if self.every else ",".join(self.names)


def _stem(path: str) -> str:
    """A log's file name without its extensions (``run3.csv.gz`` -> ``run3``)."""
    return os.path.basename(path).split(".", 1)[0]


def _picked(name: str, path: str, key: str | None) -> bool:
    return name in (path, os.path.basename(path), _stem(path)) or (key is not None and name == key)


def split_held_out(experiments, rule: HoldOut) -> tuple[list, list]:
    """``(fitted, held)`` segments of ``experiments`` under ``rule``.

    Parameters
    ----------
    experiments : list of (path, key, Segment)
        Every experiment read, in reading order: its log as given, its ``--segment-col``
        key (None for a file of one experiment) and its segment.
    rule : HoldOut

    Raises
    ------
    InputError
        A name that picks nothing (the names there are listed), K beyond the experiments
        read, or nothing left to fit.
    """
    if rule.every:
        if len(experiments) < rule.every:
            raise InputError(f"{OPTION} every:{rule.every} holds out every {rule.every}-th experiment, but the logs "
                             f"hold {len(experiments)}; give a smaller K")
        held = [i for i in range(len(experiments)) if (i + 1) % rule.every == 0]
    else:
        held = []
        for name in rule.names:
            found = [i for i, (path, key, _) in enumerate(experiments) if _picked(name, path, key)]
            if not found:
                known = sorted({_stem(path) for path, _, _ in experiments} | {key for _, key, _ in experiments if key})
                raise InputError(f"{OPTION}: no log or experiment is named {name!r} (the names: "
                                 + ", ".join(known[:12]) + (" …" if len(known) > 12 else "") + ")")
            held += [i for i in found if i not in held]
    if len(held) == len(experiments):
        raise InputError(f"{OPTION} {rule.describe()} holds out every experiment: leave some to fit")
    fitted = [seg for i, (_, _, seg) in enumerate(experiments) if i not in held]
    return fitted, [experiments[i][2] for i in sorted(held)]
