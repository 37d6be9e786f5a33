"""YAML configuration loaded into typed, immutable dataclasses, with errors that point at the line.

Every configuration file in uavdepth (flight specs, model cards, route files)
goes through :func:`load_yaml` and :func:`build`.  ``build`` walks a frozen
dataclass's fields and their type hints, so a section's schema is just its
dataclass:

* ``int``, ``float``, ``str``, ``bool``, ``Literal[...]``, ``Optional[T]``,
  ``tuple[T, ...]`` / ``tuple[A, B]``, ``list[T]`` and nested dataclasses;
* a union of dataclasses that each declare ``TYPE: ClassVar[str]`` is chosen
  by the mapping's ``type:`` key (route items, planners);
* every float must be finite (NaN and inf are refused wherever they are
  written); ``field(metadata={"range": (lo, hi)})`` bounds a number,
  ``{"min_len": n}`` / ``{"max_len": n}`` a sequence (``max_len`` before its
  entries are built), ``{"pairs_range": ((lo, hi), (lo, hi))}`` each pair
  of a list of pairs (lat/lon polygons);
* a ``__post_init__`` that raises ``ValueError`` is reported at that
  mapping's key path.

Errors are :class:`ConfigError` naming the file, the key path
(``mission.route[3].alt``) and the line, e.g.::

    demo.yaml:41: mission.route[3].altt: unknown key (did you mean 'alt'?)

Documents are bounded so that no file can hang a command or eat the memory:
at most ``MAX_YAML_BYTES``, ``MAX_YAML_NODES`` values once aliases are
expanded (a 1 KB "billion laughs" document expands to 10^9), and
``MAX_YAML_DEPTH`` levels of nesting (which also stops recursive aliases).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import re
import types
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

import yaml

from flights.common.errors import UserError

# A spec, card or mission file is kilobytes; a 10,000-item route (the most a route may have) is about 1 MB.
MAX_YAML_BYTES = 4 * 2**20
# Values in a document once aliases are expanded: a 10,000-item route is ~60,000.
MAX_YAML_NODES = 250_000
# Levels of nesting: a spec needs 6 or so.
MAX_YAML_DEPTH = 64
# libyaml composes 2-3x faster than pure Python and caps nesting itself (1000 levels), where pure Python
# would overflow its recursion; both resolve tags with the same (safe) resolver.
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_PLAIN_TAGS = ("tag:yaml.org,2002:map", "tag:yaml.org,2002:seq")


class ConfigError(UserError):
    """A configuration value the user wrote is wrong; the message says where and why."""

    def __init__(self, source: str, path: str, line: int | None, message: str):
        self.source, self.path, self.line, self.detail = source, path, line, message
        where = f"{source}:{line}" if line else source
        super().__init__(f"{where}: {path or '<top level>'}: {message}")


class Located:
    """A parsed YAML document plus the line of every key path in it."""

    def __init__(self, data: Any, lines: dict[str, int], source: str):
        self.data, self.lines, self.source = data, lines, source

    def line(self, path: str) -> int | None:
        # A missing key has no line of its own: use the nearest enclosing one.
        while path and path not in self.lines:
            path = re.sub(r"(\[\d+\]|\.?[^.\[]+)$", "", path)
        return self.lines.get(path)

    def error(self, path: str, message: str) -> ConfigError:
        return ConfigError(self.source, path, self.line(path), message)


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else str(key)


class _Builder:
    """Plain data from a composed YAML node graph, counting every value reached (aliases included)."""

    def __init__(self, source: str):
        self.source, self.lines, self.nodes = source, {}, 0
        self.scalars = yaml.constructor.SafeConstructor()

    def fail(self, node: yaml.Node, path: str, message: str) -> ConfigError:
        return ConfigError(self.source, path, node.start_mark.line + 1, message)

    def build(self, node: yaml.Node, path: str, depth: int = 0) -> Any:
        self.lines.setdefault(path, node.start_mark.line + 1)
        self.nodes += 1
        if self.nodes > MAX_YAML_NODES:
            what = f"more than {MAX_YAML_NODES:,} values once aliases are expanded"
            raise self.fail(node, path, f"{what} — an alias bomb, or far more than any spec needs")
        if depth > MAX_YAML_DEPTH:
            path = path if len(path) <= 80 else path[:60] + "..."
            raise self.fail(node, path, f"nested deeper than {MAX_YAML_DEPTH} levels (or an alias refers to itself)")
        if isinstance(node, yaml.CollectionNode) and node.tag not in _PLAIN_TAGS:
            raise self.fail(node, path, f"cannot read this value ({node.tag}: tags are not used in these files)")
        if isinstance(node, yaml.MappingNode):
            out: dict[str, Any] = {}
            for key_node, value_node in node.value:
                if not isinstance(key_node, yaml.ScalarNode):
                    raise self.fail(key_node, path, "mapping keys must be plain names, not lists or mappings")
                key = str(key_node.value)
                sub = _join(path, key)
                if key in out:
                    raise self.fail(key_node, sub, "duplicate key")
                self.lines[sub] = key_node.start_mark.line + 1
                out[key] = self.build(value_node, sub, depth + 1)
            return out
        if isinstance(node, yaml.SequenceNode):
            return [self.build(child, _join(path, i), depth + 1) for i, child in enumerate(node.value)]
        try:  # a scalar: the safe constructor resolves its tag (int, float, bool, null, str; others refused)
            return self.scalars.construct_object(node)
        except (yaml.YAMLError, ValueError, TypeError, AttributeError, OverflowError) as exc:
            problem = getattr(exc, "problem", None) or str(exc)
            raise self.fail(node, path, f"cannot read this value ({node.tag}: {problem})") from None


def parse_yaml(text: str, source: str = "<string>") -> Located:
    """Parse YAML text, keeping the line of every key path; sizes, aliases and nesting are bounded."""
    if len(text) > MAX_YAML_BYTES:
        raise ConfigError(source, "", None, _too_big(len(text), MAX_YAML_BYTES))
    try:
        root = yaml.compose(text, Loader=_LOADER)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark else None
        raise ConfigError(source, "", line, f"not valid YAML: {getattr(exc, 'problem', exc)}") from None
    except RecursionError:  # only the pure-Python composer recurses
        raise ConfigError(source, "", None, "not valid YAML: nested too deeply") from None
    builder = _Builder(source)
    data = {} if root is None else builder.build(root, "")
    return Located(data, builder.lines, source)


def _too_big(size: int, limit: int) -> str:
    return (
        f"{size / 2**20:.1f} MB is more than the {limit // 2**20} MB this kind of file may be — is it the right file?"
    )


def read_text_file(path: str | Path, max_bytes: int = MAX_YAML_BYTES) -> str:
    """A user's text file (spec, .plan, waypoints); missing, unreadable or over ``max_bytes`` is a
    :class:`UserError` naming it.  At most ``max_bytes + 1`` bytes are read, so neither a huge file nor a
    device such as /dev/zero is read into memory."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            data = f.read(max_bytes + 1)
    except FileNotFoundError:
        raise UserError(f"{p}: no such file") from None
    except OSError as exc:
        raise UserError(f"{p}: cannot read it ({exc})") from None
    if len(data) > max_bytes:
        try:
            size = max(p.stat().st_size, len(data))
        except OSError:
            size = len(data)
        raise UserError(f"{p}: {_too_big(size, max_bytes)}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"{p}: cannot read it ({exc})") from None


def load_yaml(path: str | Path) -> Located:
    """Read and parse a YAML file; a missing, unreadable or oversized file is a :class:`UserError`."""
    return parse_yaml(read_text_file(path, MAX_YAML_BYTES), str(path))


def _type_name(tp: Any) -> str:
    if tp is type(None):
        return "null"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return {int: "an integer", float: "a number", str: "a string", bool: "true/false"}.get(tp, str(tp))


def _is_union(tp: Any) -> bool:
    return get_origin(tp) is Union or isinstance(tp, types.UnionType)


def build(cls: type, value: Any, doc: Located, path: str = "") -> Any:
    """Validate ``value`` (plain YAML data) against type ``cls`` and build it."""
    return _build(cls, value, doc, path)


def _build(tp: Any, value: Any, doc: Located, path: str) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if _is_union(tp):
        options = get_args(tp)
        if value is None and type(None) in options:
            return None
        non_none = [o for o in options if o is not type(None)]
        tagged = [o for o in non_none if dataclasses.is_dataclass(o) and hasattr(o, "TYPE")]
        if tagged and len(tagged) == len(non_none):
            return _build_tagged(tagged, value, doc, path)
        errors = []
        for option in non_none:
            try:
                return _build(option, value, doc, path)
            except ConfigError as exc:
                errors.append(exc)
        raise (
            errors[-1]
            if len(errors) == 1
            else doc.error(path, f"expected {' or '.join(_type_name(o) for o in non_none)}, got {value!r}")
        )
    if origin is Literal:
        allowed = get_args(tp)
        if value not in allowed:
            raise doc.error(path, f"must be one of {', '.join(map(repr, allowed))}, got {value!r}")
        return value
    if origin in (list, tuple) or tp in (list, tuple):
        if not isinstance(value, list):
            raise doc.error(path, f"expected a list, got {value!r}")
        args = get_args(tp)
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                raise doc.error(path, f"expected {len(args)} values, got {len(value)}")
            return tuple(_build(a, v, doc, _join(path, i)) for i, (a, v) in enumerate(zip(args, value)))
        item_tp = args[0] if args else Any
        items = [_build(item_tp, v, doc, _join(path, i)) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise doc.error(path, f"expected a mapping, got {value!r}")
        args = get_args(tp)
        vt = args[1] if args else Any
        return {k: _build(vt, v, doc, _join(path, k)) for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        return _build_dataclass(tp, value, doc, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise doc.error(path, f"expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise doc.error(path, f"expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise doc.error(path, f"expected a number, got {value!r}")
        try:
            number = float(value)
        except OverflowError:
            raise doc.error(path, f"{str(value)[:20]}... is too large for a number") from None
        # NaN passes every range check (all comparisons are false) and inf most: neither is ever meant.
        if not math.isfinite(number):
            raise doc.error(path, f"expected a finite number, got {value!r}")
        return number
    if tp is str:
        if not isinstance(value, str):
            raise doc.error(path, f"expected a string, got {value!r}")
        return value
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise doc.error(path, f"expected {_type_name(tp)}, got {value!r}")


def _build_tagged(options: list[type], value: Any, doc: Located, path: str) -> Any:
    names = {o.TYPE: o for o in options}
    if not isinstance(value, dict) or "type" not in value:
        raise doc.error(path, f"expected a mapping with 'type:' one of {', '.join(names)}")
    kind = value["type"]
    if not isinstance(kind, str) or kind not in names:
        hint = difflib.get_close_matches(str(kind), names, n=1)
        extra = f" (did you mean '{hint[0]}'?)" if hint else ""
        raise doc.error(_join(path, "type"), f"unknown type {kind!r}{extra}; expected one of {', '.join(names)}")
    rest = {k: v for k, v in value.items() if k != "type"}
    return _build_dataclass(names[kind], rest, doc, path)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    # get_type_hints compiles every annotation string on each call: 80% of building a long route.
    return get_type_hints(cls)


def _build_dataclass(cls: type, value: Any, doc: Located, path: str) -> Any:
    if value is None:
        value = {}
    if not isinstance(value, dict):
        raise doc.error(path, f"expected a mapping, got {value!r}")
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in value:
        if key not in fields:
            hint = difflib.get_close_matches(key, fields, n=1)
            extra = f" (did you mean '{hint[0]}'?)" if hint else f"; known keys: {', '.join(fields)}"
            raise doc.error(_join(path, key), f"unknown key{extra}")
    kwargs = {}
    for name, f in fields.items():
        sub = _join(path, name)
        if name not in value:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise doc.error(sub, "required key is missing")
            continue
        max_len = f.metadata.get("max_len")  # checked first: building 10^6 entries to refuse them is a hang
        if max_len is not None and isinstance(value[name], list) and len(value[name]) > max_len:
            raise doc.error(sub, f"{len(value[name])} entries; at most {max_len} are allowed")
        built = _build(hints[name], value[name], doc, sub)
        _check_metadata(f, built, doc, sub)
        kwargs[name] = built
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise doc.error(path, str(exc)) from None


def _check_metadata(f: dataclasses.Field, value: Any, doc: Located, path: str) -> None:
    lo_hi = f.metadata.get("range")
    if lo_hi is not None and value is not None:
        lo, hi = lo_hi
        values = value if isinstance(value, (list, tuple)) else [value]
        for v in values:
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                raise doc.error(path, f"{v} is out of range [{lo}, {hi}]")
    min_len = f.metadata.get("min_len")
    if min_len is not None and value is not None and len(value) < min_len:
        raise doc.error(path, f"needs at least {min_len} entries, got {len(value)}")
    pairs_range = f.metadata.get("pairs_range")
    for i, pair in enumerate(value if pairs_range is not None and value is not None else ()):
        for j, (v, (lo, hi)) in enumerate(zip(pair, pairs_range)):
            if not lo <= v <= hi:
                raise doc.error(f"{path}[{i}][{j}]", f"{v} is out of range [{lo}, {hi}]")


def to_plain(obj: Any, drop_defaults: bool = False) -> Any:
    """A dataclass tree back to plain YAML-able data (tagged unions get their ``type:`` back).

    ``drop_defaults`` leaves out fields whose value is their default (``type`` is kept): the short form a
    person would write.
    """
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        if hasattr(obj, "TYPE"):
            out["type"] = obj.TYPE
        for f in dataclasses.fields(obj):
            if not f.init:
                continue
            v = getattr(obj, f.name)
            if drop_defaults and f.default is not dataclasses.MISSING and v == f.default and type(v) is type(f.default):
                continue
            out[f.name] = to_plain(v, drop_defaults)
        return out
    if isinstance(obj, (list, tuple)):
        return [to_plain(v, drop_defaults) for v in obj]
    if isinstance(obj, dict):
        return {k: to_plain(v, drop_defaults) for k, v in obj.items()}
    return obj


__all__ = ["ConfigError", "Located", "build", "load_yaml", "parse_yaml", "read_text_file", "to_plain"]
