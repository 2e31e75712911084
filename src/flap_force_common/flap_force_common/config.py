"""Configuration base of the suite's ROS-free cores: frozen dataclasses that validate themselves.

One pattern everywhere (plant, contact model, controllers, supervisor, setpoints, analysis options):

* a frozen ``@dataclass`` whose fields carry SI units in their docstrings;
* :meth:`ConfigMixin.validate` returns ``None`` or a human-readable reason, and construction raises
  ``ValueError(reason)`` (never ``assert``);
* :meth:`ConfigMixin.from_dict` / :meth:`ConfigMixin.from_yaml` build it from a mapping whose keys
  are field names: missing keys take the defaults, an unknown key is refused by name (with the known
  ones listed), YAML lists become tuples, and a YAML file's errors name the file.

This module imports neither ROS nor the plant: the cores of both packages build on it.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import fields
from numbers import Real
from typing import Any, ClassVar, Mapping

import numpy as np

__all__ = ['ConfigMixin', 'checked_kwargs', 'load_yaml_mapping', 'check_finite', 'check_positive',
           'check_nonnegative', 'first_reason']


def check_finite(name: str, value: Any) -> str | None:
    """Return a reason string when ``value`` is not a finite real number, else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        return f'{name} must be a number, got {value!r}'
    if not math.isfinite(float(value)):
        return f'{name} must be finite, got {value!r}'
    return None


def check_positive(name: str, value: Any) -> str | None:
    """Return a reason string when ``value`` is not a finite number > 0, else None."""
    reason = check_finite(name, value)
    if reason is None and not float(value) > 0.0:
        reason = f'{name} must be > 0, got {value!r}'
    return reason


def check_nonnegative(name: str, value: Any) -> str | None:
    """Return a reason string when ``value`` is not a finite number >= 0, else None."""
    reason = check_finite(name, value)
    if reason is None and not float(value) >= 0.0:
        reason = f'{name} must be >= 0, got {value!r}'
    return reason


def first_reason(*reasons: str | None) -> str | None:
    """Return the first reason that is not None (or None): ``validate()`` bodies chain checks."""
    for r in reasons:
        if r is not None:
            return r
    return None


class ConfigMixin:
    """Base of every frozen configuration dataclass of the suite.

    Subclasses are ``@dataclass(frozen=True)`` and implement :meth:`validate` (returning ``None``
    or a human-readable reason that names the field and its unit). Construction coerces the
    real-number values of ``float`` fields to ``float`` (``int`` from YAML, numpy scalars) and
    raises ``ValueError(reason)`` when :meth:`validate` refuses. Loaders :meth:`from_dict` and
    :meth:`from_yaml` refuse unknown keys by name; YAML/JSON lists become tuples so that the
    dataclass stays hashable and immutable.

    Class attributes a subclass may set:

    ``_what``
        How messages name the configuration (default: the class name).
    ``_yaml_wrapper``
        A single top-level key that may wrap the mapping in a YAML file (e.g. ``plant``).
    ``_prefix_reason``
        Prefix the ``ValueError`` of construction with the class name (default True).
    """

    _what: ClassVar[str | None] = None
    _yaml_wrapper: ClassVar[str | None] = None
    _prefix_reason: ClassVar[bool] = True

    def validate(self) -> str | None:  # pragma: no cover - overridden
        """Return None when the configuration is usable, else the reason why not."""
        return None

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if (isinstance(v, Real) and not isinstance(v, bool) and type(v) is not float
                    and 'float' in str(f.type)):
                object.__setattr__(self, f.name, float(v))
        reason = self.validate()
        if reason is not None:
            raise ValueError(f'{type(self).__name__}: {reason}' if self._prefix_reason else reason)

    @classmethod
    def _prepare(cls, kwargs: dict) -> dict:
        """Convert checked keyword arguments before construction (a hook, for nested configs)."""
        return kwargs

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None):
        """Build from a mapping, refusing unknown keys.

        Parameters
        ----------
        d : mapping or None or instance of the class
            Field values; missing fields keep their defaults. An instance is returned as is.

        Raises
        ------
        ValueError
            On unknown keys or invalid values.
        """
        if isinstance(d, cls):
            return d
        if d is None:
            d = {}
        kwargs = {k: (tuple(v) if isinstance(v, list) else v)
                  for k, v in checked_kwargs(cls, d, cls._what).items()}
        kwargs = cls._prepare(kwargs)
        try:
            return cls(**kwargs)  # type: ignore[call-arg]
        except TypeError as exc:  # e.g. wrong value type inside validate
            raise ValueError(f'{cls._what or cls.__name__}: {exc}') from exc

    @classmethod
    def from_yaml(cls, path, section: str | None = None):
        """Load from a YAML file, optionally from one top-level ``section`` of it.

        Parameters
        ----------
        path : str or os.PathLike
            YAML file.
        section : str, optional
            Top-level key holding this configuration (e.g. ``"afsmc"``). Without it a single
            top-level ``_yaml_wrapper`` key is unwrapped.

        Raises
        ------
        ValueError
            The file is not YAML, or its content is refused; the message names the file.
        """
        data = load_yaml_mapping(path, wrapper=None if section else cls._yaml_wrapper)
        if section is not None:
            if not isinstance(data, Mapping) or section not in data:
                raise ValueError(f'{cls.__name__}: section {section!r} not found in {path}')
            data = data[section]
        try:
            return cls.from_dict(data)
        except ValueError as exc:
            raise ValueError(f'{path}: {exc}') from None

    def to_dict(self) -> dict:
        """Return the fields as a plain dict (tuples become lists, nested configs dicts)."""
        out = {}
        for f in fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if isinstance(v, ConfigMixin):
                v = v.to_dict()
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    def replace(self, **changes):
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]


def checked_kwargs(cls, d: Any, what: str | None = None) -> dict:
    """Keyword arguments for ``cls(**kwargs)`` from the mapping ``d``.

    Parameters
    ----------
    cls : dataclass type
        The configuration class.
    d : mapping
        Field name -> value.
    what : str, optional
        How to name the configuration in messages (default: the class name).

    Raises
    ------
    ValueError
        ``d`` is not a mapping, or has keys that are not fields of ``cls`` (named, with the known
        ones).
    """
    what = what or cls.__name__
    if not isinstance(d, Mapping):
        raise ValueError(f'{what}: expected a mapping, got {type(d).__name__}')
    known = {f.name for f in fields(cls)}
    unknown = sorted(str(k) for k in d if k not in known)
    if unknown:
        raise ValueError(f'{what}: unknown key(s) {", ".join(unknown)} '
                         f'(known: {", ".join(sorted(known))})')
    return dict(d)


def load_yaml_mapping(path, wrapper: str | None = None):
    """Return the mapping in a YAML file (``{}`` for an empty file).

    Parameters
    ----------
    path : str or path-like
        YAML file.
    wrapper : str, optional
        A single top-level key that may wrap the mapping (e.g. ``plant``); it is unwrapped.

    Raises
    ------
    ValueError
        The file is not UTF-8 text, not valid YAML, or ends inside a line (cut: every line,
        the last one too, must end with a line end); the message names the file and the
        position.
    OSError
        The file cannot be read.
    """
    import yaml

    with open(path, encoding='utf-8') as fh:
        try:
            text = fh.read()
        except UnicodeDecodeError as exc:
            raise ValueError(f'{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at '
                             f'offset {exc.start})') from None
    if text.strip() and not text.endswith(('\n', '\r')):
        # a file cut while written or copied: the keys after the cut would silently take their
        # defaults and a cut inside a number leaves a well-formed, wrong number
        raise ValueError(f'{path}:{text.count(chr(10)) + 1}: the file ends inside this line (no '
                         f'line end after {text.splitlines()[-1][-20:]!r}): cut while it was '
                         f'written or copied? If the file is complete, end it with a newline')
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f'{path}: not valid YAML: {" ".join(str(exc).split())}') from None
    if data is None:
        data = {}
    if wrapper is not None and isinstance(data, Mapping) and set(data) == {wrapper}:
        data = data[wrapper]
    return data
