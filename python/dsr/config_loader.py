"""The one YAML-to-dataclass loader of every stage (prior, data, sim, rl, student, tasks).

A stage's config is a tree of dataclasses; a YAML file is a mapping of the same shape in which every key is
optional. ``read_yaml_profile`` reads a shipped profile (``configs/<section>/<name>.yaml``) or a YAML path and
resolves ``base:`` inheritance; ``build_dataclass`` turns the mapping into the dataclass, rejecting unknown keys
and checking every value's type, with the dotted key named in the error (``configs/rl/cpu.yaml: unknown key(s)
'network.actor_hidden'; known in network: [...]``); ``deep_merge`` and ``merge_overrides`` lay overrides on top.

``base:`` inheritance: a file may name a base, either a profile name of the same section (``base: cpu``) or a
YAML path relative to the file (``base: other.yaml``). The base is read the same way (it may have a base of its
own) and the file's keys are laid over it with ``deep_merge``: nested mappings merge key by key, lists and scalars
replace. ``base`` itself is not part of the result.

File paths inside a file (``path_keys``): a key that holds a file path (``object.mesh`` of a task) is relative to
the file that sets it. ``read_yaml_profile(..., path_keys=("object.mesh",))`` resolves such values (a string or a
list of strings) against their own file's folder before the files are merged, so that a base's path keeps meaning
the base's file. Keys a file does not inherit (``own_keys``: a task file's ``task:``, the name it declares) are
dropped from its base's mapping before the merge.
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import types
import typing
from pathlib import Path
from typing import Any

from dsr.paths import config_dir

__all__ = ["read_yaml_profile", "profile_path", "known_profiles", "deep_merge", "merge_overrides",
           "build_dataclass", "build_kwargs", "field_default", "split_where", "plain", "config_diff"]


# ---------------------------------------------------------------------------------------------- messages
def _at(where: str, key: str) -> str:
    """``where: key`` (just ``key`` without a ``where``)."""
    return f"{where}: {key}" if where else key


def split_where(where: str) -> tuple[str, str]:
    """``"<file>: <dotted.root>"`` (or just the root) -> (``"<file>"`` or "", ``"<dotted.root>."``): for the
    stages whose messages name keys from a root (``sim.physics.substeps``), the ``where`` and ``prefix`` of
    ``build_dataclass``."""
    label, _, root = where.rpartition(": ")
    return label, f"{root}." if root else ""


# ---------------------------------------------------------------------------------------------- reading YAML
def known_profiles(section: str) -> list[str]:
    """The shipped profile names of a section (the stems of ``configs/<section>/*.yaml``)."""
    return sorted(p.stem for p in config_dir(section).glob("*.yaml"))


def _is_profile_name(name: str | Path) -> bool:
    """A name without a suffix is a shipped profile; anything with one (``x.yaml``) is a path."""
    return not Path(name).suffix


def profile_path(section: str, profile_or_path: str | Path, error: type = ValueError, where: str = "",
                 relative_to: Path | None = None) -> Path:
    """The file of a shipped profile name (``configs/<section>/<name>.yaml``) or of a YAML path (relative to
    ``relative_to`` when given and the path is relative); raises ``error`` when there is no such profile or file
    (``where``: what names it, e.g. ``"a.yaml: base"``)."""
    if _is_profile_name(profile_or_path):
        p = config_dir(section, f"{profile_or_path}.yaml")
        if not p.is_file():
            raise error(_at(where, f"{section} config {str(profile_or_path)!r} not found: not a shipped profile; "
                                   f"known profiles: {known_profiles(section)} (or a YAML path)"))
        return p
    p = Path(profile_or_path)
    if relative_to is not None and not p.is_absolute():
        p = relative_to / p
    if not p.is_file():
        raise error(_at(where, f"{section} config {p} not found: no such file"))
    return p


def _read_mapping(path: Path, error: type) -> dict:
    """One YAML file's top-level mapping (an empty file is an empty mapping)."""
    import yaml

    try:
        with open(path) as f:
            d = yaml.safe_load(f)
    except yaml.YAMLError as e:
        raise error(f"{path}: not valid YAML ({e})") from None
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise error(f"{path}: expected a mapping at the top level, got {type(d).__name__}")
    return d


def _resolve_paths(d: dict, path: Path, path_keys: tuple[str, ...]) -> dict:
    """``d`` (the mapping of file ``path``) with the values of the dotted ``path_keys`` it sets (a string or a
    list of strings) made absolute against the file's folder; a value of another type is left for the builder."""
    for key in path_keys:
        *parents, leaf = key.split(".")
        node = d
        for k in parents:
            node = node.get(k) if isinstance(node, dict) else None
        if not isinstance(node, dict) or not isinstance(node.get(leaf), (str, list)):
            continue
        v = node[leaf]
        if isinstance(v, list) and not all(isinstance(x, str) for x in v):
            continue
        absolute = [str((path.parent / x).resolve()) if x else x for x in ([v] if isinstance(v, str) else v)]
        node[leaf] = absolute[0] if isinstance(v, str) else absolute
    return d


def _read_with_bases(section: str, path: Path, error: type, chain: tuple[Path, ...],
                     path_keys: tuple[str, ...] = (), own_keys: tuple[str, ...] = ()) -> dict:
    """The file's mapping laid over its base's (recursively), without the base's ``own_keys``; ``chain``: the
    files that led here, for cycles."""
    if path.resolve() in {p.resolve() for p in chain}:
        raise error(f"{chain[0]}: base: inheritance cycle {' -> '.join(str(p) for p in chain + (path,))}")
    d = _resolve_paths(_read_mapping(path, error), path, path_keys)
    if "base" not in d:
        return d
    base = d.pop("base")
    if not isinstance(base, str) or not base:
        raise error(f"{path}: base: expected a {section} profile name or a YAML path, got {base!r}")
    # a missing base is an error of this file, whatever error the caller gives for a missing top-level file
    base_path = profile_path(section, base, error, f"{path}: base", relative_to=path.parent)
    inherited = _read_with_bases(section, base_path, error, chain + (path,), path_keys, own_keys)
    return deep_merge({k: v for k, v in inherited.items() if k not in own_keys}, d)


def read_yaml_profile(section: str, profile_or_path: str | Path, error: type = ValueError,
                      not_found: type | None = None, path_keys: tuple[str, ...] = (),
                      own_keys: tuple[str, ...] = ()) -> tuple[dict, Path]:
    """The resolved mapping of a shipped profile (``configs/<section>/<name>.yaml``, a name without a suffix) or
    of a YAML path, and the file it came from. ``base:`` inheritance is resolved (see the module docstring);
    ``path_keys``: dotted keys whose values are file paths relative to the file that sets them, returned absolute;
    ``own_keys``: top-level keys a file does not inherit from its base (a task file's ``task:``, its own name).

    An unknown profile name or a missing file raises ``not_found`` (default: ``error``), naming the known
    profiles; a file that is not a mapping, a bad or missing base and an inheritance cycle raise ``error``."""
    path = profile_path(section, profile_or_path, not_found or error)
    return _read_with_bases(section, path, error, (), tuple(path_keys), tuple(own_keys)), path


# ---------------------------------------------------------------------------------------------- merging
def deep_merge(base: dict, override: dict) -> dict:
    """``base`` with ``override`` on top, as a new mapping (neither input is changed): where both hold a mapping
    under a key, the two merge key by key (recursively); any other value of ``override`` (a scalar, a list, a
    mapping over a non-mapping) replaces ``base``'s."""
    out = copy.deepcopy(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def merge_overrides(d: dict, overrides: dict) -> dict:
    """A loaded mapping with keyword overrides of its top-level keys on top (``deep_merge``); None values are
    dropped, so that an unset command-line option keeps the file's value."""
    return deep_merge(d, {k: v for k, v in overrides.items() if v is not None})


# ---------------------------------------------------------------------------------------------- building
def field_default(f: dataclasses.Field) -> Any:
    """A dataclass field's default (a fresh one for ``default_factory``), or ``dataclasses.MISSING``."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


@functools.lru_cache(maxsize=None)
def _hints(cls: type) -> dict:
    """The resolved field annotations of ``cls`` (empty when they cannot be resolved: the defaults decide)."""
    try:
        return typing.get_type_hints(cls)
    except Exception:  # a class with annotations naming local types: fall back to the defaults' types
        return {}


def _split_optional(hint: Any) -> tuple[Any, bool]:
    """``X | None`` -> (X, True); ``X`` -> (X, False)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return (args[0] if len(args) == 1 else Any), len(args) < len(typing.get_args(hint))
    return hint, False


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _coerce(v: Any, hint: Any, default: Any, key: str, error: type) -> Any:
    """``v`` checked against the field's type, as that type (ints to float for float fields, lists to tuples for
    tuple fields). The type is the annotation's; a bare ``tuple``/``list`` takes its elements from the default:
    a tuple of ints (layer widths) may have any non-zero length, a tuple of floats keeps the default's length
    (ranges, xyz), a list holds strings (file names)."""
    kind, optional = _split_optional(hint)
    if kind is Any or not isinstance(kind, type):
        kind = type(default) if default is not dataclasses.MISSING and default is not None else None
    if v is None:
        if optional or default is None:
            return None
        raise error(f"{key}: may not be null")
    if kind is bool:
        if not isinstance(v, bool):
            raise error(f"{key}: expected a bool, got {v!r}")
    elif kind is int:
        if not isinstance(v, int) or isinstance(v, bool):
            raise error(f"{key}: expected an int, got {v!r}")
    elif kind is float:
        if not _number(v):
            raise error(f"{key}: expected a number, got {v!r}")
        return float(v)
    elif kind is str:
        if not isinstance(v, str):
            raise error(f"{key}: expected a string, got {v!r}")
    elif kind is dict:
        if not isinstance(v, dict):
            raise error(f"{key}: expected a mapping, got {v!r}")
        return copy.deepcopy(v)
    elif kind is list:
        if not isinstance(v, (list, tuple)) or not all(isinstance(x, str) for x in v):
            raise error(f"{key}: expected a list of strings, got {v!r}")
        return list(v)
    elif kind is tuple:
        return _coerce_tuple(v, default, key, error)
    return v


def _coerce_tuple(v: Any, default: Any, key: str, error: type) -> tuple:
    """A tuple field: integers of any non-zero length when the default holds ints, else as many numbers as the
    default has (any number of them without a default), as floats."""
    if isinstance(default, tuple) and default and all(isinstance(x, int) and not isinstance(x, bool)
                                                      for x in default):
        if not isinstance(v, (list, tuple)) or not v or \
                not all(isinstance(x, int) and not isinstance(x, bool) for x in v):
            raise error(f"{key}: expected a non-empty list of integers, got {v!r}")
        return tuple(int(x) for x in v)
    n = len(default) if isinstance(default, tuple) else None
    if not isinstance(v, (list, tuple)) or (n is not None and len(v) != n) or not all(_number(x) for x in v):
        raise error(f"{key}: expected a list of {'' if n is None else f'{n} '}numbers, got {v!r}")
    return tuple(float(x) for x in v)


def _nested_class(hint: Any, default: Any) -> type | None:
    """The dataclass of a nested section (from the annotation, else the default), or None for a plain value."""
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return hint
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        return type(default)
    return None


def build_kwargs(cls: type, mapping: Any, where: str, prefix: str = "", error: type = ValueError) -> dict:
    """The checked constructor arguments of dataclass ``cls`` for the keys ``mapping`` sets (nested dataclass
    fields built recursively, the other fields coerced by ``_coerce``); for classes that are constructed another
    way (``build_dataclass`` is the usual entry). ``prefix``: the dotted path of ``mapping`` in the file."""
    section = prefix.rstrip(".")
    if not isinstance(mapping, dict):
        got = type(mapping).__name__
        raise error(_at(where, f"{section}: expected a mapping, got {got}" if section else
                        f"expected a mapping at the top level, got {got}"))
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - set(fields), key=str)
    if unknown:
        raise error(_at(where, f"unknown key(s) {', '.join(repr(f'{prefix}{k}') for k in unknown)}; "
                               f"known in {section or 'the top level'}: {sorted(fields)}"))
    hints = _hints(cls)
    kw = {}
    for k, v in mapping.items():
        default = field_default(fields[k])
        sub = _nested_class(hints.get(k), default)
        if sub is not None:
            kw[k] = build_dataclass(sub, v, where, f"{prefix}{k}.", error)
        else:
            kw[k] = _coerce(v, hints.get(k, Any), default, _at(where, f"{prefix}{k}"), error)
    return kw


def build_dataclass(cls: type, mapping: Any, where: str, prefix: str = "", error: type = ValueError):
    """Dataclass ``cls`` from a mapping of the same shape: every key optional (the field defaults fill in),
    nested mappings for nested dataclasses. An unknown key or a value of the wrong type raises ``error`` naming
    the dotted key: ``<where>: unknown key(s) 'network.actor_hidden'; known in network: [...]``,
    ``<where>: network.latent_dim: expected an int, got 'big'``. ``where`` names the source (a file); ``prefix``
    the dotted path of ``mapping`` inside it ("" at the top)."""
    return cls(**build_kwargs(cls, mapping, where, prefix, error))


def plain(x: Any) -> Any:
    """A dataclass-derived value (``dataclasses.asdict``) as plain YAML types: tuples as lists, recursively."""
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return [plain(v) for v in x]
    return x


def config_diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two config dicts, as 'key: a != b'."""
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k, "<missing>"), b.get(k, "<missing>")
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}: {va!r} != {vb!r}")
    return out
