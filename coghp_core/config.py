"""One typed config base for every agent and the expert: dataclass fields are the schema.

`from_dict` coerces each value to its field's declared type (JSON ints to floats, lists to tuples)
and refuses anything else with a one-line `ConfigError` that names the key, the type and the value;
an unknown key gets a "did you mean" from the known ones; a number outside its field's range
(`RANGES`, by field name, the same for every agent and the expert) is refused likewise. Configs come
from three places (presets, `--set` on the command line, files written by earlier runs), so the
check lives here once.
"""
from __future__ import annotations

import difflib
import math
import types
import typing
from dataclasses import asdict, dataclass, fields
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


@dataclass(frozen=True)
class Range:
    """An interval of allowed values; an open end excludes its bound, None leaves that side unbounded."""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def contains(self, value: float) -> bool:
        low_ok = self.low is None or (value > self.low if self.low_open else value >= self.low)
        high_ok = self.high is None or (value < self.high if self.high_open else value <= self.high)
        return low_ok and high_ok

    def __str__(self) -> str:
        low = "-inf" if self.low is None else f"{self.low:g}"
        high = "inf" if self.high is None else f"{self.high:g}"
        left = "(" if self.low_open or self.low is None else "["
        right = ")" if self.high_open or self.high is None else "]"
        return f"{left}{low}, {high}{right}"


_POSITIVE, _NON_NEGATIVE, _UNIT = Range(0, None, low_open=True), Range(0), Range(0, 1)
_WIDTH = Range(1, 65536)  # layer widths and batch sizes: beyond this a CPU or GPU runs out of memory
# Allowed values by field name, for every config class that has the field (tuples: each item).
RANGES: dict[str, Range] = {
    "lr": Range(0, 1, low_open=True), "discount": Range(0, 1, low_open=True, high_open=True),
    "tau": Range(0, 1, low_open=True), "expectile": Range(0.5, 1, high_open=True), "batch_size": _WIDTH,
    "alpha": _NON_NEGATIVE, "high_alpha": _NON_NEGATIVE, "low_alpha": _NON_NEGATIVE, "subgoal_alpha": _NON_NEGATIVE,
    "action_alpha": _NON_NEGATIVE, "adv_clip": _POSITIVE, "subgoal_weight": _NON_NEGATIVE,
    "action_weight": _NON_NEGATIVE, "low_actor_weight": _NON_NEGATIVE, "subgoal_discount": Range(0, 1, low_open=True),
    "value_p_curgoal": _UNIT, "value_p_trajgoal": _UNIT, "value_p_randomgoal": _UNIT,
    "layer_norm_eps": Range(0, 1, low_open=True), "eps": _POSITIVE, "oracle_speed": _POSITIVE,
    "hidden_dims": _WIDTH, "actor_hidden_dims": _WIDTH, "value_hidden_dims": _WIDTH, "decoder_hidden_dims": _WIDTH,
    "feature_dim": _WIDTH, "mixer_hidden": _WIDTH, "rep_dim": _WIDTH, "latent_dim": _WIDTH,
    "dim_per_component": _WIDTH, "num_mixer_blocks": Range(1, 64), "transformer_layers": Range(1, 64),
    "num_critics": Range(1, 64), "target_entropy_multiplier": _NON_NEGATIVE, "actor_fc_scale": _POSITIVE,
    "distance_hidden_dims": _WIDTH, "distance_latent_dim": _WIDTH, "distance_dim_per_component": _WIDTH,
    "distance_eps": _POSITIVE,
}


def check_range(key: str, value: Any) -> None:
    """ConfigError if `value` (a number, or a tuple of them) lies outside RANGES[key]; other keys pass."""
    allowed = RANGES.get(key)
    if allowed is None or value is None:
        return
    for item in value if isinstance(value, tuple) else (value,):
        if not allowed.contains(item):
            raise ConfigError(f"{key} must be in {allowed}, got {value!r}; give a value in that range")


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
        for key, value in typed.items():
            check_range(key, value)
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
