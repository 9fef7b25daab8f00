"""Field types of the wire schemas, each checking one value.

A message dataclass declares each field's type with ``wire(Spec)``; the codec
runs the checks on encode and on decode, so a sender's bug is caught before it
leaves and a peer's bug before it reaches an algorithm. Every failure raises a
``FieldError`` subclass that names the field and what is wrong.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from .errors import ArrayDtypeError, ArrayShapeError, FieldError, NonFiniteValue

INT64_MAX = 2**63 - 1
NAME_RE = re.compile(r"^[A-Za-z0-9_.\-]{1,128}$")

FLOATS = ("float16", "float32", "float64")
INTS = ("int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64")
NUMERIC = FLOATS + INTS + ("bool",)


def wire(spec: Spec, **kwargs: Any):
    """A dataclass field whose wire type is ``spec``."""
    return field(metadata={"wire": spec}, **kwargs)


def wire_specs(cls) -> dict[str, Spec]:
    return {f.name: f.metadata["wire"] for f in fields(cls)}


class Spec:
    def check(self, name: str, value: Any) -> Any:
        """Return the value (normalised) or raise a FieldError naming ``name``."""
        raise NotImplementedError


@dataclass(frozen=True)
class Int(Spec):
    min: int = 0
    max: int = INT64_MAX

    def check(self, name, value):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise FieldError(f"{name}: expected an int, got {type(value).__name__}")
        if not self.min <= int(value) <= self.max:
            raise FieldError(f"{name}: {value} is outside [{self.min}, {self.max}]")
        return int(value)


@dataclass(frozen=True)
class Float(Spec):
    finite: bool = True

    def check(self, name, value):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise FieldError(f"{name}: expected a float, got {type(value).__name__}")
        value = float(value)
        if self.finite and not math.isfinite(value):
            raise NonFiniteValue(f"{name}: must be finite, got {value}")
        return value


@dataclass(frozen=True)
class Str(Spec):
    """A string; ``name=True`` restricts it to a key-expression-safe name."""

    name: bool = False
    max_len: int = 256

    def check(self, name, value):
        if not isinstance(value, str):
            raise FieldError(f"{name}: expected a str, got {type(value).__name__}")
        if len(value) > self.max_len:
            raise FieldError(f"{name}: longer than {self.max_len} characters")
        if self.name and not NAME_RE.match(value):
            raise FieldError(f"{name}: {value!r} is not a name (1-128 of A-Z a-z 0-9 _ . -)")
        return value


@dataclass(frozen=True)
class Array(Spec):
    """A numpy array of one of ``dtypes`` with ``ndim`` dims (None: 1 to 8)."""

    dtypes: tuple[str, ...] = NUMERIC
    ndim: int | None = None
    finite: bool = False

    def check(self, name, value):
        if not isinstance(value, np.ndarray):
            raise FieldError(f"{name}: expected a numpy array, got {type(value).__name__}")
        if value.dtype.name not in self.dtypes:
            raise ArrayDtypeError(f"{name}: dtype {value.dtype} not allowed; expected one of {', '.join(self.dtypes)}")
        if self.ndim is not None and value.ndim != self.ndim:
            raise ArrayShapeError(f"{name}: expected {self.ndim} dims, got shape {value.shape}")
        if not 0 < value.ndim <= 8 and self.ndim is None:
            raise ArrayShapeError(f"{name}: expected 1 to 8 dims, got shape {value.shape}")
        if self.finite and value.dtype.kind == "f" and not np.isfinite(value).all():
            raise NonFiniteValue(f"{name}: holds NaN or infinity")
        return value


@dataclass(frozen=True)
class Scalar(Spec):
    """A config-like value: int, float, bool, str, or a list of ints/floats."""

    def check(self, name, value):
        if isinstance(value, (bool, str)):
            return Str(max_len=1024).check(name, value) if isinstance(value, str) else value
        if isinstance(value, (int, np.integer)):
            return Int(min=-INT64_MAX).check(name, value)
        if isinstance(value, (float, np.floating)):
            return Float().check(name, value)
        if isinstance(value, (list, tuple)) and len(value) <= 64:
            return [self.check(f"{name}[{i}]", v) for i, v in enumerate(value)]
        raise FieldError(f"{name}: expected an int, float, bool, str or short list, got {type(value).__name__}")


@dataclass(frozen=True)
class Map(Spec):
    """A dict from names to values of one spec."""

    value: Spec
    max_items: int = 4096

    def check(self, name, value):
        if not isinstance(value, dict):
            raise FieldError(f"{name}: expected a map, got {type(value).__name__}")
        if len(value) > self.max_items:
            raise FieldError(f"{name}: more than {self.max_items} entries")
        out = {}
        for k, v in value.items():
            if not isinstance(k, str) or not NAME_RE.match(k):
                raise FieldError(f"{name}: key {k!r} is not a name (1-128 of A-Z a-z 0-9 _ . -)")
            out[k] = self.value.check(f"{name}[{k!r}]", v)
        return out


@dataclass(frozen=True)
class Optional(Spec):
    inner: Spec

    def check(self, name, value):
        return None if value is None else self.inner.check(name, value)


@dataclass(frozen=True)
class Nested(Spec):
    """A nested schema dataclass, carried as a map of its fields."""

    cls: type

    def check(self, name, value):
        if isinstance(value, self.cls):
            return value
        if not isinstance(value, dict):
            raise FieldError(f"{name}: expected a {self.cls.__name__} map, got {type(value).__name__}")
        return build(self.cls, value, prefix=f"{name}.")


def build(cls, values: dict, prefix: str = ""):
    """Check a map of field values against ``cls`` and construct it."""
    specs = wire_specs(cls)
    missing = specs.keys() - values.keys()
    if missing:
        raise FieldError(f"{cls.__name__}: missing field(s) {', '.join(prefix + m for m in sorted(missing))}")
    extra = values.keys() - specs.keys()
    if extra:
        names = ", ".join(prefix + str(e) for e in sorted(map(str, extra)))
        raise FieldError(f"{cls.__name__}: unknown field(s) {names}")
    return cls(**{k: values[k] for k in specs})


def check_fields(obj, prefix: str = "") -> None:
    """Check and normalise every field of a schema dataclass in place."""
    for name, spec in wire_specs(type(obj)).items():
        object.__setattr__(obj, name, spec.check(prefix + name, getattr(obj, name)))


def to_map(obj) -> dict:
    """A schema dataclass as a plain map (nested ones too), arrays left as is."""
    out = {}
    for name, spec in wire_specs(type(obj)).items():
        value = getattr(obj, name)
        out[name] = to_map(value) if isinstance(spec, Nested) else value
    return out
