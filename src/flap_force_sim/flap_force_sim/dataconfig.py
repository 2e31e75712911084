"""Strict loading of frozen-dataclass configurations, shared by every core of the suite.

One rule everywhere: a configuration is built from a mapping whose keys are field names; missing keys
take the defaults, an unknown key is refused by name (with the known ones listed), and a YAML file's
errors name the file. The cores (contact model, plant, setpoints, controllers) call these two helpers
from their own ``from_dict`` / ``from_yaml``; ``flap_force_control`` imports them from here because the
dependency between the packages points that way.
"""
from __future__ import annotations

from dataclasses import fields
from typing import Any, Mapping

__all__ = ['checked_kwargs', 'load_yaml_mapping']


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
    """The mapping in a YAML file (``{}`` for an empty file).

    Parameters
    ----------
    path : str or path-like
        YAML file.
    wrapper : str, optional
        A single top-level key that may wrap the mapping (e.g. ``plant``); it is unwrapped.

    Raises
    ------
    ValueError
        The file is not valid YAML (the message names the file and the position).
    OSError
        The file cannot be read.
    """
    import yaml

    with open(path, encoding='utf-8') as fh:
        try:
            data = yaml.safe_load(fh)
        except yaml.YAMLError as exc:
            raise ValueError(f'{path}: not valid YAML: {" ".join(str(exc).split())}') from None
    if data is None:
        data = {}
    if wrapper is not None and isinstance(data, Mapping) and set(data) == {wrapper}:
        data = data[wrapper]
    return data
