"""YAML as people type it, read safely: the one loader for every YAML file rip reads.

PyYAML's ``SafeLoader`` follows YAML 1.1, where ``5e-5`` and ``1E3`` are strings (a float
needs a dot there); lab users write them as numbers, and YAML 1.2 reads them so.
:class:`RipLoader` is a ``SafeLoader`` (no Python objects, no code) that also

- reads YAML 1.2 floats: ``5e-5``, ``1E3``, ``+2.5e+3``, ``.5``;
- reads YAML 1.2 integers: ``04000`` is 4000 (not YAML 1.1's octal 2048; ``0o4000`` is
  octal), and ``1:00`` is the text it looks like (not YAML 1.1's sexagesimal 60);
- counts nodes while composing, so a long list is refused after :data:`MAX_NODES`
  nodes, not once the whole document is built;
- refuses a duplicate key (the last one would silently win) naming it and its line;
- refuses aliases that expand beyond :data:`MAX_NODES` nodes (a "billion laughs"
  bomb of 1.6 KB otherwise becomes gigabytes once anything walks it), nesting deeper
  than :data:`MAX_DEPTH`, and integers of more than :data:`MAX_DIGITS` digits.
"""

from __future__ import annotations

import re

import yaml

from rip_cli.core.errors import InputError
from rip_cli.core.inputs import env_limit

#: Most nodes a document may expand to by default (aliases counted each time they are
#: used); RIP_MAX_YAML_NODES raises it.
MAX_NODES = 10_000
NODES_HINT = "RIP_MAX_YAML_NODES=N raises the limit"


def max_nodes() -> int:
    """The node limit of this command: RIP_MAX_YAML_NODES, else :data:`MAX_NODES`."""
    return int(min(env_limit("RIP_MAX_YAML_NODES", MAX_NODES, "YAML values"), 2**40))
#: Deepest nesting of mappings and sequences.
MAX_DEPTH = 32
#: Longest integer literal, in digits.
MAX_DIGITS = 400

# YAML 1.2 (core schema) integers: decimal (leading zeros too), 0o octal, 0x hex; 0b and
# '_' as PyYAML has them; no sexagesimal.
_INT_12 = re.compile(r"^(?:[-+]?[0-9][0-9_]*|[-+]?0o[0-7_]+|[-+]?0x[0-9a-fA-F_]+|[-+]?0b[01_]+)$")
_INT_BASES = {"0o": 8, "0x": 16, "0b": 2}

# YAML 1.2 (core schema) floats, and YAML 1.1's with a dot, as SafeLoader has them.
_FLOAT_12 = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)?\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
    re.X,
)


class _Refused(yaml.YAMLError):
    """A document rip will not read; ``message`` says why, ``line`` where (1-based)."""

    def __init__(self, message: str, mark=None):
        super().__init__(message)
        self.message = message
        self.line = None if mark is None else mark.line + 1


class RipLoader(yaml.SafeLoader):
    """``SafeLoader`` with YAML 1.2 floats, no duplicate keys and bounded expansion."""

    _depth = 0
    _nodes = 0
    _max_nodes = MAX_NODES

    def compose_node(self, parent, index):
        self._depth += 1
        self._nodes += 1
        try:
            if self._depth > MAX_DEPTH:
                raise _Refused(f"nested more than {MAX_DEPTH} levels deep", self.peek_event().start_mark)
            if self._nodes > self._max_nodes:
                # Counted as the parser goes: a 2-million-item list stops here, not once built.
                raise _Refused(f"holds more than {self._max_nodes} values; not a rig file ({NODES_HINT})",
                               self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            self.flatten_mapping(node)
            seen: dict = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:
                    raise _Refused("a mapping key is itself a list or mapping", key_node.start_mark) from None
                if key in seen:
                    raise _Refused(
                        f"duplicate key '{str(key)[:40]}' (first at line {seen[key] + 1}); each key may appear once",
                        key_node.start_mark,
                    )
                seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node):
        digits = sum(ch.isdigit() for ch in str(node.value))
        if digits > MAX_DIGITS:
            raise _Refused(f"an integer of {digits} digits; no rig value needs more than {MAX_DIGITS}", node.start_mark)
        text = str(self.construct_scalar(node)).replace("_", "")
        sign = -1 if text.startswith("-") else 1
        text = text.lstrip("+-")
        base = _INT_BASES.get(text[:2].lower(), 10)
        try:
            return sign * int(text[2:] if base != 10 else text, base)
        except ValueError:  # an explicit !!int on text that is none (1:00, 0o9)
            raise _Refused(f"'{text[:40]}' is tagged !!int but is not a YAML 1.2 integer", node.start_mark) from None


RipLoader.add_constructor("tag:yaml.org,2002:int", RipLoader.construct_yaml_int)
# A resolver list of our own (add_implicit_resolver would append after YAML 1.1's).
_OWN = ("tag:yaml.org,2002:float", "tag:yaml.org,2002:int")
RipLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag not in _OWN]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
for _first in "-+0123456789.":
    RipLoader.yaml_implicit_resolvers.setdefault(_first, []).insert(0, ("tag:yaml.org,2002:float", _FLOAT_12))
for _first in "-+0123456789":
    RipLoader.yaml_implicit_resolvers[_first].insert(1, ("tag:yaml.org,2002:int", _INT_12))


def _expanded_size(root, most: int) -> int:
    """Nodes of the document with every alias expanded, counted without expanding them."""
    sizes: dict[int, int] = {}
    open_nodes: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, done = stack.pop()
        if id(node) in sizes:
            continue
        if not done and id(node) in open_nodes:
            raise _Refused("an alias refers to the mapping or list that contains it", node.start_mark)
        children = []
        if isinstance(node, yaml.SequenceNode):
            children = node.value
        elif isinstance(node, yaml.MappingNode):
            children = [item for pair in node.value for item in pair]
        if done:
            sizes[id(node)] = min(1 + sum(sizes[id(child)] for child in children), 10 * most)
            open_nodes.discard(id(node))
            continue
        open_nodes.add(id(node))
        stack.append((node, True))
        stack.extend((child, False) for child in children if id(child) not in sizes)
    return sizes[id(root)]


def load_yaml(text: str, where: str):
    """Parse one YAML document; an :class:`InputError` naming ``where`` and the line if not."""
    loader = None
    most = max_nodes()
    try:
        loader = RipLoader(text)
        loader._max_nodes = most
        node = loader.get_single_node()
        if node is None:
            return None
        size = _expanded_size(node, most)
        if size > most:
            raise _Refused(f"expands to more than {most} values (aliases used over and over); "
                           f"not a rig file ({NODES_HINT})")
        return loader.construct_document(node)
    except _Refused as exc:
        at = f", line {exc.line}" if exc.line else ""
        raise InputError(f"{where}{at}: {exc.message}") from None
    except yaml.reader.ReaderError:
        raise InputError(f"{where}: holds characters YAML does not allow (control codes); not a rig file") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        detail = f" ({str(problem)[:80]})" if problem else ""
        raise InputError(f"{where}: not valid YAML{at}{detail}") from None
    except RecursionError:
        raise InputError(f"{where}: nested too deeply to be read") from None
    except ValueError as exc:  # a constructor's conversion (a malformed timestamp, ...)
        raise InputError(f"{where}: a value cannot be read ({str(exc)[:80]})") from None
    finally:
        if loader is not None:
            loader.dispose()
