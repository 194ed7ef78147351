"""Estimator settings as data (the scikit-learn convention), so they travel with artefacts.

A constructor only stores its arguments, each under its own name; :func:`get_params`
reads them back and :func:`json_params` makes them JSON-safe (a nested strategy, such
as a differentiator, becomes its ``to_dict()``). ``rip identify`` writes the settings
of its estimators into the meta of the rho artefact, and ``rip report`` rebuilds the
same estimators from there.
"""

from __future__ import annotations

import inspect


def get_params(obj) -> dict:
    """The constructor's arguments of ``obj``, by name (values as stored)."""
    names = [name for name, p in inspect.signature(type(obj).__init__).parameters.items()
             if name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    return {name: getattr(obj, name) for name in names if hasattr(obj, name)}


def json_params(obj) -> dict:
    """:func:`get_params` with every value JSON-safe: strategies as ``to_dict()``."""
    return {name: _jsonable(value) for name, value in get_params(obj).items()}


def _jsonable(value):
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if hasattr(value, "to_dict"):
        return value.to_dict()
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if hasattr(value, "tolist"):  # NumPy scalars and arrays
        return value.tolist()
    return repr(value)


class Estimator:
    """Mixin: ``get_params()`` for a class whose constructor only stores its arguments."""

    def get_params(self) -> dict:
        return get_params(self)
