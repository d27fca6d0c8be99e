"""One typed config base for every agent and the expert: dataclass fields are the schema.

`from_dict` coerces each value to its field's declared type (JSON ints to floats, lists to tuples)
and refuses anything else with a one-line `ConfigError` that names the key, the type and the value;
an unknown key gets a "did you mean" from the known ones. Configs come from three places (presets,
`--set` on the command line, files written by earlier runs), so the check lives here once.
"""
from __future__ import annotations

import difflib
import math
import types
import typing
from dataclasses import asdict, fields
from typing import Any, TypeVar

from coghp_core.errors import ConfigError

C = TypeVar("C")


def _type_name(tp: Any) -> str:
    if typing.get_origin(tp) is tuple:
        item = typing.get_args(tp)[0]
        return "a list of " + {int: "integers", float: "finite numbers", str: "strings"}.get(item, str(item))
    if typing.get_origin(tp) is dict:
        return "an object"
    return {int: "an integer", float: "a finite number", bool: "true or false", str: "a string"}.get(tp, str(tp))


def coerce(key: str, value: Any, tp: Any) -> Any:
    """`value` as type `tp` (bool, int, float, str, tuple[X, ...], dict[str, X] or X | None); ConfigError otherwise."""
    def bad() -> ConfigError:
        return ConfigError(f"{key} must be {_type_name(tp)}, got {value!r}")

    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return coerce(key, value, args[0])
    if origin is dict:
        if not isinstance(value, dict):
            raise bad()
        return dict(value)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise bad()
        item = typing.get_args(tp)[0]
        try:
            return tuple(coerce(key, v, item) for v in value)
        except ConfigError:
            raise bad() from None
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise bad()
    if tp is int:
        # 2.0 (a JSON float) is still the integer 2; 2.5 is not.
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not float(value).is_integer():
            raise bad()
        return int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise bad()
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise bad()
        return value
    raise TypeError(f"config field {key} has an unsupported type {tp!r}")  # a programming error, not input


def unknown_key_error(cls: type, key: str) -> ConfigError:
    names = [f.name for f in fields(cls)]
    close = difflib.get_close_matches(key, names, n=1)
    hint = f"; did you mean {close[0]}?" if close else f"; known keys: {', '.join(names)}"
    return ConfigError(f"unknown {cls.__name__} key {key!r}{hint}")


def from_dict(cls: type[C], values: dict[str, Any]) -> C:
    """An instance of the dataclass `cls` from `values` (checked and coerced), then `validate()`d if it has one."""
    hints = typing.get_type_hints(cls)
    known = {f.name for f in fields(cls)}
    for key in values:
        if key not in known:
            raise unknown_key_error(cls, key)
    try:
        typed = {k: coerce(k, v, hints[k]) for k, v in values.items()}
    except ConfigError as exc:
        raise ConfigError(f"config key {exc}") from None
    cfg = cls(**typed)
    if hasattr(cfg, "validate"):
        cfg.validate()
    return cfg


class TypedConfig:
    """Mixin for config dataclasses: `from_dict` (typed, see `from_dict` above) and `to_dict`."""

    @classmethod
    def from_dict(cls, values: dict[str, Any]):
        return from_dict(cls, values)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
