"""Write a node's parameter defaults as a ROS 2 parameter file with units and ranges as comments.

Used to generate ``config/<node>.yaml`` from the node's own ParamSpec list, so the shipped file and
the declarations cannot drift apart (a test compares them).
"""
from __future__ import annotations

import math


def _fmt(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, float):
        if math.isinf(v):
            return '.inf' if v > 0 else '-.inf'
        return repr(v)
    if isinstance(v, (list, tuple)):
        if all(isinstance(x, str) for x in v) and v:
            return '[' + ', '.join(_fmt(x) for x in v) + ']'
        return '[' + ', '.join(_fmt(float(x)) for x in v) + ']'
    return str(v)


def render(node_name: str, specs, header: str = '') -> str:
    """ROS 2 parameter-file text for ``specs`` (nested by the dots in the names)."""
    lines = [f'# {line}' if line else '#' for line in header.splitlines()]
    lines += [f'{node_name}:', '  ros__parameters:']
    open_groups: list[str] = []
    for s in specs:
        *groups, leaf = s.name.split('.')
        common = 0
        while common < min(len(groups), len(open_groups)) and groups[common] == open_groups[common]:
            common += 1
        open_groups = open_groups[:common]
        for g in groups[common:]:
            lines.append('    ' + '  ' * len(open_groups) + f'{g}:')
            open_groups.append(g)
        note = f' [{s.unit}]' if s.unit else ''
        if s.choices:
            note += ' one of ' + '|'.join(s.choices)
        elif s.min is not None or s.max is not None:
            note += f' range {s.min}..{s.max}'
        if s.read_only:
            note += ' (read only)'
        text = '    ' + '  ' * len(open_groups) + f'{leaf}: {_fmt(s.default)}'
        lines.append(text.ljust(46) + '#' + note if note else text)
    return '\n'.join(lines) + '\n'


def load_flat(path, node_name: str) -> dict:
    """Read a parameter file back as ``{dotted.name: value}``."""
    import yaml

    with open(path, encoding='utf-8') as fh:
        data = yaml.safe_load(fh)
    out = {}

    def walk(prefix, d):
        for k, v in d.items():
            name = f'{prefix}.{k}' if prefix else str(k)
            if isinstance(v, dict):
                walk(name, v)
            else:
                out[name] = v
    walk('', data[node_name]['ros__parameters'])
    return out
