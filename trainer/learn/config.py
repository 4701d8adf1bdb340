"""Typed configs from plain dicts and back: config is typed data and travels with the run.

Algorithm configs are dataclasses that may nest other dataclasses (`data`, `policy`, `eval`).
`build(Config, {"steps": 10, "eval": {"every": 5}})` fills them from JSON-able options and
rejects unknown keys and wrongly typed values, so a bad option fails before a run starts.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")


def to_dict(cfg: Any) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """Nested dict merge: `over` wins; dicts merge key by key."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def build(cls: type[T], options: dict[str, Any] | None = None) -> T:
    options = dict(options or {})
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(options) - set(fields))
    if unknown:
        raise ValueError(f"{cls.__module__}.{cls.__name__}: unknown option(s) {', '.join(unknown)}; "
                         f"known: {', '.join(fields)}")
    kwargs = {}
    for name, value in options.items():
        default = _default(fields[name])
        if isinstance(value, dict) and dataclasses.is_dataclass(default):
            # options for a nested config refine the algorithm's own default for it (CPL's policy
            # has lr 1e-4), they do not start over from the nested class's defaults
            value = merge(to_dict(default), value)
        kwargs[name] = _coerce(hints[name], value, name)
    return cls(**kwargs)


def _default(f: dataclasses.Field) -> Any:
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None if f.default is dataclasses.MISSING else f.default


def _coerce(tp: Any, value: Any, name: str) -> Any:
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ValueError(f"option {name!r} must be a mapping, got {value!r}")
        return build(tp, value)
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(inner[0], value, name)
    if origin is typing.Literal:
        if value not in args:
            raise ValueError(f"option {name!r} must be one of {', '.join(map(str, args))}, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ValueError(f"option {name!r} must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"option {name!r} must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"option {name!r} must be a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"option {name!r} must be a string, got {value!r}")
        return value
    return value
