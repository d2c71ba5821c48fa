"""One configuration tree per command: nested dataclasses, their JSON form, and one way to override them.

A command's configuration is a tree of dataclasses (``TrainConfig`` holds ``ppo``, ``env`` and its
``env.rewards``, ...). A leaf is named by its dotted path, e.g. ``env.rewards.contact_reward`` or
``ppo.learning_rate``. Every command with a configuration offers the same two ways to change it:

* ``--set PATH=VALUE`` (repeatable) reaches every leaf. The text is converted to the leaf's annotated type
  (``int``, ``float`` finite only, ``bool`` as true/false, ``str`` with its choices, ``Literal``,
  ``X | None`` with ``none``, tuples as comma-separated values ``0,2``); a bad value or an unknown path is
  one line naming the path and what was expected (close names are suggested).
* Named flags for the common leaves, generated from a ``{path: Flag}`` table (or from the field metadata
  ``help`` / ``flag`` / ``choices``): ``--learning-rate X``, booleans ``--x`` / ``--no-x``, tuples
  ``--actor-hidden 64 64``, and switches that set one value (``--no-contact-reward`` sets the weight to 0).

Flags and ``--set`` default to "not given", so :func:`given` returns only what the user wrote (a preset
can then fill in the rest). :func:`to_dict` / :func:`from_dict` are the JSON form recorded with every
result; :func:`from_dict` is strict (unknown or missing keys, wrong types and non-finite numbers are
refused in one line), since a recorded configuration may come from an older version or from someone else.

Example:
    >>> parser = argparse.ArgumentParser()
    >>> add_arguments(parser, TrainConfig, flags_from_metadata(TrainConfig))  # doctest: +SKIP
    >>> args = parser.parse_args(["--envs", "8", "--set", "env.rewards.contact_reward=0"])  # doctest: +SKIP
    >>> given(args, TrainConfig)  # doctest: +SKIP
    {('env', 'num_envs'): 8, ('env', 'rewards', 'contact_reward'): 0.0}
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from contrack.core.argtypes import finite_float, parse_finite
from contrack.core.errors import UserError

Path = tuple[str, ...]
"""A leaf's field names from the root, e.g. ``("env", "rewards", "contact_reward")``."""

SET_FLAG = "--set"
_SET_DEST = "config_set"
_DEST_PREFIX = "cfg__"
_NO_CONST = object()


@dataclass(frozen=True)
class Flag:
    """A named command-line flag of one leaf.

    Attributes:
        name: the flag without its dashes (``"envs"`` -> ``--envs``).
        help: help text (the default is appended).
        choices: allowed values of a ``str`` leaf.
        const: when given, the flag takes no value and sets the leaf to ``const`` (a switch such as
            ``--no-contact-reward``, which sets that weight to 0).
        type: the argparse type when the leaf's own is not enough (a ranged float such as
            :data:`~contrack.core.argtypes.POSITIVE_FLOAT`); floats are always finite.
        metavar: the value's name in the help.
    """

    name: str
    help: str = ""
    choices: tuple[str, ...] | None = None
    const: Any = _NO_CONST
    type: Callable[[str], Any] | None = None
    metavar: str | None = None


def dotted(path: Path) -> str:
    return ".".join(path)


# ---------------------------------------------------------------------------------------------- the tree


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def leaves(cls: type, prefix: Path = ()) -> Iterator[tuple[Path, dataclasses.Field, Any]]:
    """Yield ``(path, field, type)`` for every leaf field of the (nested) config dataclass ``cls``."""
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            yield from leaves(tp, (*prefix, f.name))
        else:
            yield (*prefix, f.name), f, tp


def get(config: Any, path: Path) -> Any:
    """The value at ``path``."""
    for name in path:
        config = getattr(config, name)
    return config


def replace(config: Any, overrides: Mapping[Path, Any], _prefix: Path = ()) -> Any:
    """A copy of ``config`` with ``overrides`` (path -> value) applied.

    A value a dataclass refuses in its ``__post_init__`` (``ValueError``) becomes a :class:`UserError`
    naming that dataclass's path.
    """
    changes: dict[str, Any] = {}
    nested: dict[str, dict[Path, Any]] = {}
    for path, value in overrides.items():
        if len(path) == 1:
            changes[path[0]] = value
        else:
            nested.setdefault(path[0], {})[path[1:]] = value
    for name, sub in nested.items():
        changes[name] = replace(getattr(config, name), sub, (*_prefix, name))
    try:
        return dataclasses.replace(config, **changes)
    except ValueError as exc:
        raise UserError(f"{dotted(_prefix) or type(config).__name__}: {exc}") from None


def to_dict(config: Any) -> dict[str, Any]:
    """The JSON-ready nested dict of a config (tuples become lists when written as JSON)."""
    return dataclasses.asdict(config)


def from_dict(cls: type, data: Any, prefix: Path = ()) -> Any:
    """Rebuild a config dataclass from :func:`to_dict` output (e.g. read back from JSON); strict.

    Raises :class:`UserError` naming the dotted path for an unknown key, a missing key (a file written by
    an older version), a value of the wrong type or a non-finite number.
    """
    where = dotted(prefix) or "config"
    if not isinstance(data, dict):
        raise UserError(f"{where}: {_kind(data)} (expected an object)")
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(map(str, set(data) - set(names)))
    missing = [n for n in names if n not in data]
    if missing:
        extra = f"; unknown {', '.join(unknown)}" if unknown else ""
        raise UserError(
            f"{where}: missing {', '.join(missing)}{extra} (written by another version of contrack, "
            "which recorded other settings)"
        )
    if unknown:
        raise UserError(f"{where}: unknown key(s) {', '.join(unknown)} (expected {', '.join(names)})")
    kwargs = {}
    for f in dataclasses.fields(cls):
        tp, path = hints[f.name], (*prefix, f.name)
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            kwargs[f.name] = from_dict(tp, data[f.name], path)
        else:
            try:
                kwargs[f.name] = _convert(data[f.name], tp, f.metadata.get("choices"), text=False)
            except ValueError as exc:
                raise UserError(f"{dotted(path)}: {exc}") from None
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise UserError(f"{where}: {exc}") from None


def _kind(value: Any) -> str:
    return "null" if value is None else f"a {type(value).__name__} {value!r:.40}"


def _convert(value: Any, tp: Any, choices: tuple | None, text: bool) -> Any:
    """``value`` as type ``tp``: parsed from a string (``text``, :func:`coerce`) or checked as read from JSON;
    ``ValueError`` saying what was expected otherwise."""

    def bad(expected: str) -> ValueError:
        return ValueError(f"expected {expected}" if text else f"{_kind(value)} (expected {expected})")

    inner = _optional_inner(tp)
    if inner is not tp:
        none = value.strip().lower() in ("none", "null") if text else value is None
        return None if none else _convert(value, inner, choices, text)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Literal:
        tp, choices = str, args
    if origin is tuple:
        if any(typing.get_origin(a) is tuple or a is Any for a in args):
            raise ValueError("cannot be set from the command line")
        if not text and not isinstance(value, (list, tuple)):
            raise bad(f"a list, {_type_name(tp)}")
        items = [p for p in value.replace(" ", ",").split(",") if p] if text else list(value)
        elems = _tuple_elems(tp, len(items))
        if elems is None:
            raise ValueError(
                f"expected {_type_name(tp)}" if text else f"{len(items)} values (expected {_type_name(tp)})"
            )
        return tuple(_convert(v, e, None, text) for v, e in zip(items, elems))
    if text:
        value = value.strip()
    if tp is bool:
        words = {
            "true": True,
            "1": True,
            "yes": True,
            "on": True,
            "false": False,
            "0": False,
            "no": False,
            "off": False,
        }
        if text and value.lower() in words:
            return words[value.lower()]
        if not text and isinstance(value, bool):
            return value
        raise bad("true or false")
    if tp is int:
        if text:
            try:
                return int(value)
            except ValueError:
                raise ValueError(f"'{value}' is not an integer") from None
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("an integer")
        return value
    if tp is float:
        if text:
            return parse_finite(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise bad("a finite number")
        return float(value)
    if tp is str:
        if not isinstance(value, str) or (choices is not None and value not in choices):
            raise bad(f"one of {', '.join(map(str, choices))}" if choices is not None else "a string")
        return value
    if tp is Any and not text:
        return value
    raise ValueError("cannot be set from the command line")


def _tuple_elems(tp: Any, n: int) -> tuple | None:
    """Element types of ``n`` values of tuple type ``tp`` (None when ``n`` does not fit)."""
    args = typing.get_args(tp)
    if len(args) == 2 and args[1] is Ellipsis:
        return (args[0],) * n
    return args if len(args) == n else None


def _type_name(tp: Any) -> str:
    if tp in (int, float, str, bool):
        return {int: "an integer", float: "a finite number", str: "a string", bool: "true or false"}[tp]
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"comma-separated values, each {_type_name(args[0])}"
        return f"{len(args)} comma-separated values ({', '.join(_type_name(a) for a in args)})"
    if origin is typing.Literal:
        return f"one of {', '.join(map(str, args))}"
    if _optional_inner(tp) is not tp:
        return f"{_type_name(_optional_inner(tp))} or none"
    return str(tp)


# ---------------------------------------------------------------------------------------------- text values


def coerce(text: str, tp: Any, choices: tuple[str, ...] | None = None) -> Any:
    """``text`` converted to type ``tp``; ``ValueError`` with a one-line reason otherwise.

    Floats must be finite (``nan`` and ``inf`` are refused), booleans are ``true/false`` (also
    ``1/0``, ``yes/no``, ``on/off``), tuples are comma-separated, ``X | None`` accepts ``none``.
    """
    return _convert(text, tp, choices, text=True)


def _type_label(tp: Any) -> str:
    """The short type word of ``--set`` errors: ``float``, ``int``, ``bool``, ``str``, ``tuple``."""
    if _optional_inner(tp) is not tp:
        return _type_label(_optional_inner(tp))
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return "choice"
    if origin is tuple:
        return "tuple"
    return getattr(tp, "__name__", str(tp))


def leaf_index(cls: type) -> dict[str, tuple[Path, dataclasses.Field, Any]]:
    """Dotted path -> ``(path, field, type)`` of every leaf of ``cls``."""
    return {dotted(p): (p, f, tp) for p, f, tp in leaves(cls)}


def unknown_setting(name: str, known: list[str], flag: str = SET_FLAG) -> UserError:
    """One line for an unknown path, suggesting close names (or the top-level groups)."""
    close = difflib.get_close_matches(name, known, n=4, cutoff=0.6)
    if not close:  # a misspelt last part: compare the last components
        tail = name.rsplit(".", 1)[-1]
        close = [k for k in known if k.rsplit(".", 1)[-1] == tail][:4]
        close = close or [k for k in known if difflib.get_close_matches(tail, [k.rsplit(".", 1)[-1]], cutoff=0.75)][:4]
    if close:
        hint = f"did you mean {', '.join(close)}?"
    else:
        groups = sorted({k.split(".", 1)[0] for k in known})
        hint = f"settings start with one of {', '.join(groups)}" if len(known) > 40 else f"known: {', '.join(known)}"
    return UserError(f"{flag} {name}: unknown setting ({hint})")


def parse_set(item: str, cls: type, flag: str = SET_FLAG) -> tuple[Path, Any]:
    """One ``PATH=VALUE`` item for the tree ``cls``: ``(path, value)``; :class:`UserError` otherwise."""
    name, sep, raw = item.partition("=")
    name = name.strip()
    if not sep or not name:
        raise UserError(f"{flag} {item}: expected PATH=VALUE (e.g. {flag} {_example(cls)})")
    index = leaf_index(cls)
    if name not in index:
        raise unknown_setting(name, list(index), flag)
    path, f, tp = index[name]
    choices = f.metadata.get("choices")
    try:
        return path, coerce(raw, tp, choices)
    except ValueError as exc:
        label = "choice" if choices else _type_label(tp)
        raise UserError(f"{flag} {name}={raw}: not a valid {label} ({exc})") from None


def _example(cls: type) -> str:
    path, _, tp = next(iter(leaves(cls)))
    return f"{dotted(path)}={'true' if tp is bool else 'VALUE'}"


# ---------------------------------------------------------------------------------------------- argparse


def flags_from_metadata(cls: type) -> dict[Path, Flag]:
    """``{path: Flag}`` of the leaves whose field metadata has ``help`` (name from ``flag`` or the field)."""
    out = {}
    for path, f, _ in leaves(cls):
        if "help" in f.metadata:
            out[path] = Flag(
                f.metadata.get("flag", f.name.replace("_", "-")), f.metadata["help"], f.metadata.get("choices")
            )
    return out


def _dest(path: Path) -> str:
    return _DEST_PREFIX + "__".join(path)


def add_arguments(
    parser: argparse.ArgumentParser,
    cls: type,
    flags: Mapping[Path, Flag],
    skip: tuple[str, ...] = (),
    set_help: str = "",
) -> None:
    """Add ``--set PATH=VALUE`` and one flag per entry of ``flags`` (leaves of ``cls``) to ``parser``.

    Flags default to "not given" (``argparse.SUPPRESS``) so :func:`given` can tell an explicit value from
    the default. ``skip`` lists flag names to leave out. Flag names must be unique.
    """
    index = {p: (f, tp) for p, f, tp in leaves(cls)}
    default = cls()
    seen: set[str] = set()
    groups: dict[str, argparse._ArgumentGroup] = {}
    for path, flag in flags.items():
        if path not in index:
            raise ValueError(f"flag --{flag.name}: {dotted(path)} is not a setting of {cls.__name__}")
        if flag.name in seen:
            raise ValueError(f"duplicate config flag --{flag.name}")
        seen.add(flag.name)
        if flag.name in skip:
            continue
        f, tp = index[path]
        if len(path) == 1:
            group: Any = parser
        else:
            group = groups.setdefault(path[0], parser.add_argument_group(f"{path[0]} options"))
        value = get(default, path)
        shown = " ".join(map(str, value)) if isinstance(value, tuple) else value
        kwargs: dict[str, Any] = {"dest": _dest(path), "default": argparse.SUPPRESS}
        if flag.const is not _NO_CONST:
            group.add_argument(f"--{flag.name}", action="store_const", const=flag.const, help=flag.help, **kwargs)
            continue
        kwargs["help"] = flag.help if value is None else f"{flag.help} (default: {shown})"
        base = _optional_inner(tp)
        if base is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(base) is tuple:
            kwargs.update(nargs="+", type=_flag_type(typing.get_args(base)[0]), metavar="N")
        elif base in (int, float, str) or typing.get_origin(base) is typing.Literal:
            kwargs["type"] = flag.type or _flag_type(base if base in (int, float) else str)
            choices = flag.choices or f.metadata.get("choices") or typing.get_args(base) or None
            if choices:
                kwargs["choices"] = choices
            else:
                kwargs["metavar"] = flag.metavar or {int: "N", float: "X", str: "S"}[base]
        else:  # pragma: no cover - guarded by the flag tables
            raise TypeError(f"unsupported flag type {tp!r} for {dotted(path)}")
        group.add_argument(f"--{flag.name}", **kwargs)
    example = set_help or f"e.g. {SET_FLAG} {_example(cls)}"
    parser.add_argument(
        SET_FLAG,
        action="append",
        default=[],
        dest=_SET_DEST,
        metavar="PATH=VALUE",
        help=f"set any configuration value by its dotted path, as in the recorded config ({example}); repeatable",
    )


def _optional_inner(tp: Any) -> Any:
    """``X`` for ``X | None`` (``Optional[X]``), else ``tp`` itself."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and type(None) in typing.get_args(tp):
        return next(a for a in typing.get_args(tp) if a is not type(None))
    return tp


def _flag_type(tp: type) -> Any:
    """The argparse type of a leaf: floats must be finite (``--learning-rate nan`` is a flag error)."""
    return finite_float if tp is float else tp


def given(args: argparse.Namespace, cls: type, flags: Mapping[Path, Flag] | None = None) -> dict[Path, Any]:
    """The config values the user gave explicitly (flags and ``--set``), keyed by path.

    A path given both by a flag and by ``--set`` (or twice by ``--set`` with different values) is refused.
    """
    out: dict[Path, Any] = {}
    for key, value in vars(args).items():
        if key.startswith(_DEST_PREFIX):
            out[tuple(key[len(_DEST_PREFIX) :].split("__"))] = tuple(value) if isinstance(value, list) else value
    via_flag = set(out)
    seen: dict[Path, Any] = {}
    for item in getattr(args, _SET_DEST, None) or []:
        path, value = parse_set(item, cls)
        if path in via_flag:
            name = flag_of(path, flags or {})
            raise UserError(f"{SET_FLAG} {dotted(path)}: also given as {name} (give it once)")
        if path in seen and seen[path] != value:
            raise UserError(f"{SET_FLAG} {dotted(path)}: given twice with different values")
        seen[path] = value
    out.update(seen)
    return out


def flag_of(path: Path, flags: Mapping[Path, Flag]) -> str:
    """How a user sets ``path``: its flag (``--envs``), else ``--set env.rewards.contact_reward``."""
    flag = flags.get(path)
    if flag is not None and flag.const is _NO_CONST:
        return f"--{flag.name}"
    return f"{SET_FLAG} {dotted(path)}"


def differences(old: Any, new: Any) -> list[Path]:
    """Paths of the leaves whose values differ between two configs of the same tree."""
    return [p for p, _, _ in leaves(type(new)) if get(old, p) != get(new, p)]


__all__ = [
    "Flag",
    "Path",
    "SET_FLAG",
    "add_arguments",
    "coerce",
    "differences",
    "dotted",
    "flag_of",
    "flags_from_metadata",
    "from_dict",
    "get",
    "given",
    "leaf_index",
    "leaves",
    "parse_set",
    "replace",
    "to_dict",
    "unknown_setting",
]
