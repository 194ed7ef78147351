"""What an artefact's ``meta`` says about the artefacts it was made from (its ``lineage``).

Each artefact's meta carries the metas of its inputs that were artefacts themselves
(docs/contract.md, Artefacts), so a gains artefact knows the linear model it was designed
on and, through it, the identification and its logs. The walks up that chain live here,
beside the loaders, so no consumer spells the meta's keys.
"""

from __future__ import annotations

#: Most metas a walk up a lineage visits: a chain rip writes is a handful deep; a deeper
#: one was made by hand (the meta's own depth is bounded when loaded, this bounds the fan-out).
MAX_VISITS = 64


def designed_from(gains_meta: dict) -> dict | None:
    """The model gains were designed from, as recorded in their lineage.

    Follows ``gains -> linear -> model``: returns the linear artefact's first input
    (``{"path", "sha256", "schema"?}``; a ``rip.rho/1`` artefact or a rig file), or
    ``None`` when the gains carry no such record.
    """
    for linear_meta in gains_meta.get("lineage", []):
        if not isinstance(linear_meta, dict):
            continue
        for entry in linear_meta.get("inputs", []):
            if isinstance(entry, dict) and entry.get("sha256") and entry.get("role") is None:
                return entry
    return None


def log_options_of(meta: dict) -> tuple[dict | None, str | None]:
    """The identify log options found up an artefact's lineage, and the rho artefact's command.

    Returns ``(options, where)``: ``options`` the dict ``rip identify`` recorded in the
    ``rip.rho/1`` meta (``None`` when the lineage holds no identification); ``where`` the
    command that recorded them, as typed (``rip identify …``). Breadth first: the
    nearest identification wins.
    """
    stack = [meta]
    seen = 0
    while stack and seen < MAX_VISITS:
        current = stack.pop(0)
        seen += 1
        if not isinstance(current, dict):
            continue
        options = current.get("log_options")
        if isinstance(options, dict):
            command = current.get("command")
            # argv[0] is wherever rip was installed; the command as typed starts with rip.
            where = " ".join(["rip", *map(str, command[1:])]) if isinstance(command, list) and command else "rip identify"
            return options, where
        lineage = current.get("lineage")
        if isinstance(lineage, list):
            stack.extend(lineage)
    return None, None


def lineage_fit(meta: dict) -> dict[str, float]:
    """The R² figures (``r2_E``, ``r2_F``, …) an identification recorded in its ``fit``, found
    anywhere up ``meta``'s lineage (depth first, the last parent first); empty when none."""
    stack = [meta]
    while stack:
        current = stack.pop()
        fit = current.get("fit")
        if isinstance(fit, dict):
            r2 = {k: v for k, v in fit.items() if "r2" in k.lower() and isinstance(v, (int, float))}
            if r2:
                return r2
        stack.extend(entry for entry in current.get("lineage", []) if isinstance(entry, dict))
    return {}
