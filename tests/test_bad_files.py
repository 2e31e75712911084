"""Bad input files: CNC path CSV, I/O profiles, plant and contact YAML.

Malformed, partial (cut mid-line) and oversized files for the loaders
(:meth:`flap_force_control.path.PolishPath.from_csv`, :func:`flap_force_sim.daq.load_profile`,
``PlantParams.from_yaml`` / ``ContactParams.from_yaml``): each must be refused with a ValueError
whose one-line message names the file and the line (or the key), never another exception (a
traceback at the user). ROS-free except the setpoint node's ``path_file`` refusal at run time,
marked ``ros`` on its own.

Where a loader does not do this today the test is ``xfail(strict=True)`` with the behaviour seen,
so a fix shows up as an XPASS. (The three former xfails, a path or plant/contact YAML cut inside
a line and a 50 MB path file, are fixed: every line must end with a line end, and path files
are limited to 16 MiB.)
"""
from __future__ import annotations

import math
import os
import re
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_PATH = ROOT / 'src/flap_force_control/paths/blade_section.csv'
PROFILE = ROOT / 'src/flap_force_sim/config/io_profiles/wago_750_352.yaml'
PLANT_YAML = ROOT / 'src/flap_force_sim/config/plant.yaml'
CONTACT_YAML = ROOT / 'src/flap_force_sim/config/contact.yaml'

#: A refusal message longer than this is not "one line" a user can read (the longest seen here:
#: 794 characters, a tmp path plus the list of the plant's known keys).
MAX_MESSAGE = 2000


def refusal(fn, path, *, line=None, key=None, max_len=MAX_MESSAGE) -> str:
    """Call ``fn(path)``; return its refusal after checking what every refusal must be.

    A ValueError (anything else fails the test as the traceback a user would see), one line, at
    most ``max_len`` characters, naming the file and ``line`` (``:N:`` or ``line N``) or ``key``.
    """
    try:
        fn(str(path))
    except ValueError as exc:
        msg = str(exc)
    else:
        raise AssertionError(f'{Path(path).name} was accepted')
    assert '\n' not in msg and 'Traceback' not in msg, msg[:MAX_MESSAGE]
    assert len(msg) <= max_len, f'refusal is {len(msg)} characters: {msg[:200]}...'
    assert Path(path).name in msg, f'refusal does not name the file: {msg}'
    if line is not None:
        assert re.search(rf'(:{line}:|line {line}\b)', msg), \
            f'refusal does not name line {line}: {msg}'
    if key is not None:
        assert key in msg, f'refusal does not name the key {key!r}: {msg}'
    return msg


def _cut_mid_line(text: str, line: int, where: float = 0.5) -> str:
    """``text`` cut inside its 1-based ``line`` (``where``: fraction of that line kept)."""
    lines = text.splitlines(True)
    start = sum(len(ln) for ln in lines[:line - 1])
    return text[:start + max(1, round(len(lines[line - 1].rstrip('\n')) * where))]


# =========================================================================== CNC path files
def _from_csv(path):
    from flap_force_control.path import PolishPath
    return PolishPath.from_csv(path)


def _sample_lines():
    return SAMPLE_PATH.read_text(encoding='utf-8').splitlines(True)


def _first_data_line() -> int:
    lines = _sample_lines()
    header = next(i for i, ln in enumerate(lines) if ln.strip() and not ln.startswith('#'))
    return header + 2


MALFORMED_PATHS = {
    # name: (text, line the refusal must name)
    'non_numeric': ('x,y,z\n0,0,0\n1,0,0\n1,abc,0\n2,0,0\n3,0,0\n', 4),
    'nan': ('x,y,z\n0,0,0\n1,0,0\nnan,1,0\n2,0,0\n3,0,0\n', 4),
    'inf': ('x,y,z\n0,0,0\n1,0,0\n2,inf,0\n2,0,0\n3,0,0\n', 4),
    'wrong_column_count': ('x,y,z\n0,0,0\n1,0\n2,0,0\n3,0,0\n', 3),
    'unknown_column': ('x,y,q\n0,0,0\n', 1),
    'duplicate_column': ('x,y,z,x\n0,0,0,0\n', 1),
    'missing_header': ('0,0,0\n1,0,0\n2,0,0\n3,0,0\n', 1),
    'header_only': ('# comment\nx,y,z\n', 2),
    'empty': ('', 1),
    'too_few_points': ('x,y,z\n0,0,0\n1,0,0\n', 3),
    'zero_feed': ('x,y,z,feed\n0,0,0,100\n1,0,0,0\n2,0,0,100\n3,0,0,100\n', 3),
    'negative_feed': ('x,y,z,feed\n0,0,0,100\n1,0,0,-5\n2,0,0,100\n3,0,0,100\n', 3),
    'zero_normal': ('x,y,z,nx,ny,nz\n0,0,0,0,0,1\n1,0,0,0,0,0\n2,0,0,0,0,1\n3,0,0,0,0,1\n', 3),
    'partial_normals': ('x,y,z,nx,ny\n0,0,0,0,1\n', 1),
    'duplicate_point': ('x,y,z\n0,0,0\n1,0,0\n1,0,0\n3,0,0\n', 4),
    'semicolons': ('x;y;z\n0;0;0\n', 1),
}


@pytest.mark.parametrize('case', sorted(MALFORMED_PATHS))
def test_malformed_path_file_is_refused_naming_file_and_line(tmp_path, case):
    text, line = MALFORMED_PATHS[case]
    f = tmp_path / f'{case}.csv'
    f.write_text(text, encoding='utf-8')
    refusal(_from_csv, f, line=line)


def test_path_file_of_binary_garbage_is_refused(tmp_path):
    f = tmp_path / 'garbage.csv'
    f.write_bytes(bytes(range(256)) * 64)
    refusal(_from_csv, f, line=0)


def test_missing_path_file_is_refused(tmp_path):
    refusal(_from_csv, tmp_path / 'no_such.csv', line=0)


@pytest.mark.parametrize('cut', ['in_first_field', 'after_a_comma', 'in_a_middle_field'])
def test_path_file_cut_mid_line_is_refused_naming_the_cut_line(tmp_path, cut):
    """The sample path cut inside a data line: the short line is refused, naming it."""
    text = SAMPLE_PATH.read_text(encoding='utf-8')
    line = _first_data_line() + 160
    raw = _sample_lines()[line - 1]
    if cut == 'in_first_field':
        kept = 2
    elif cut == 'after_a_comma':
        kept = raw.index(',') + 1
    else:
        kept = [m.start() for m in re.finditer(',', raw)][3] - 1
    start = sum(len(ln) for ln in _sample_lines()[:line - 1])
    f = tmp_path / f'cut_{cut}.csv'
    f.write_text(text[:start + kept], encoding='utf-8')
    refusal(_from_csv, f, line=line)


def test_path_file_cut_in_its_last_field_is_refused(tmp_path):
    lines = _sample_lines()
    line = _first_data_line() + 160
    raw = lines[line - 1].rstrip('\n')
    start = sum(len(ln) for ln in lines[:line - 1])
    f = tmp_path / 'cut_in_last_field.csv'
    f.write_text(''.join(lines)[:start + len(raw) - 3], encoding='utf-8')
    refusal(_from_csv, f, line=line)


def _big_path_text(target_bytes: int) -> tuple[str, int]:
    """Return a valid path text of about ``target_bytes`` and its number of lines."""
    n = 20000
    block = ''.join(f'{100 * math.cos(k * 1e-4):.6f},{100 * math.sin(k * 1e-4):.6f},'
                    f'{{z}}.{k:05d}\n' for k in range(n))
    parts, size, z = ['x,y,z\n'], 6, 0
    while size < target_bytes:
        chunk = block.replace('{z}', str(z))
        parts.append(chunk)
        size += len(chunk)
        z += 1
    return ''.join(parts), 1 + z * n


def test_large_path_file_with_a_bad_last_line_is_refused_naming_it(tmp_path):
    """12 MB of good points, then one bad line: refused naming it, in bounded time.

    12 MB: under the 16 MiB limit.
    """
    text, nlines = _big_path_text(12 * 2 ** 20)
    f = tmp_path / 'big_bad_end.csv'
    f.write_text(text + '1.0,2.0,oops\n', encoding='utf-8')
    t0 = time.monotonic()
    refusal(_from_csv, f, line=nlines + 1)
    dt = time.monotonic() - t0
    print(f'\n{f.stat().st_size / 2 ** 20:.0f} MB path file ({nlines + 1} lines) refused in '
          f'{dt:.1f} s', file=sys.stderr)
    assert dt < 30.0


def test_path_file_with_a_10mb_line_of_digits_is_refused(tmp_path):
    f = tmp_path / 'long_digits.csv'
    f.write_text('x,y,z\n' + '1' * 10_000_000 + ',1,2\n', encoding='utf-8')
    refusal(_from_csv, f, line=2)


def test_path_file_with_a_10mb_line_of_commas_is_refused(tmp_path):
    f = tmp_path / 'long_commas.csv'
    f.write_text('x,y,z\n' + '1,' * 5_000_000 + '1\n', encoding='utf-8')
    refusal(_from_csv, f, line=2)


def test_path_file_with_a_10mb_non_numeric_field_gives_a_short_refusal(tmp_path):
    f = tmp_path / 'long_field.csv'
    f.write_text('x,y,z\n' + 'a' * 10_000_000 + ',1,2\n', encoding='utf-8')
    refusal(_from_csv, f, line=2)


def test_oversized_path_file_is_refused_for_its_size(tmp_path):
    """50 MB (comment lines before the sample path): refused for its size before it is read.

    Before: accepted; 150000 points took 3.4 s, so tens of seconds in the node.
    """
    f = tmp_path / 'big_padded.csv'
    pad = ('#' + ' ' * 98 + '\n') * (50 * 2 ** 20 // 100)
    f.write_text(pad + SAMPLE_PATH.read_text(encoding='utf-8'), encoding='utf-8')
    t0 = time.monotonic()
    msg = refusal(_from_csv, f)
    assert 'too large' in msg and '16 MiB' in msg, msg
    assert time.monotonic() - t0 < 1.0


# =========================================================================== I/O profiles
def _load_profile(path):
    from flap_force_sim import daq
    return daq.load_profile(path)


def _profile_with(old: str, new: str) -> str:
    text = PROFILE.read_text(encoding='utf-8')
    assert old in text, old
    return text.replace(old, new, 1)


def _profile_line(snippet: str) -> int:
    text = PROFILE.read_text(encoding='utf-8')
    return text[:text.index(snippet)].count('\n') + 1


MALFORMED_PROFILES = {
    # name: (text, line, key)
    'unclosed_list': ('profile:\n  channels: [\n', 3, None),
    'tab_indent': ('profile:\n\tmodule: x\n', 2, None),
    'top_level_list': ('- 1\n- 2\n', None, 'expected a mapping'),
    'unknown_key': (_profile_with('  device_id: 1', '  device_idd: 1'),
                    _profile_line('  device_id: 1'), 'device_idd'),
    'nan_rate': (_profile_with('max_rate: 1000.0', 'max_rate: .nan'),
                 _profile_line('max_rate: 1000.0'), 'max_rate'),
    'string_rate': (_profile_with('max_rate: 1000.0', 'max_rate: fast'),
                    _profile_line('max_rate: 1000.0'), 'max_rate'),
    'unknown_quantity': (_profile_with('    force:\n', '    torque:\n'),
                         _profile_line('    force:\n'), 'torque'),
    'unknown_channel_key': (_profile_with('      signal_unit: V', '      signal_unt: V'),
                            _profile_line('      signal_unit: V'), 'signal_unt'),
}


@pytest.mark.parametrize('case', sorted(MALFORMED_PROFILES))
def test_malformed_profile_is_refused_naming_file_and_line_or_key(tmp_path, case):
    text, line, key = MALFORMED_PROFILES[case]
    f = tmp_path / f'{case}.yaml'
    f.write_text(text, encoding='utf-8')
    refusal(_load_profile, f, line=line, key=key)


def _data_lines(text: str) -> list[int]:
    return [i for i, ln in enumerate(text.splitlines(), start=1)
            if ln.strip() and not ln.lstrip().startswith('#') and len(ln.strip()) > 3]


def _sweep_cuts(fn, source: Path, tmp_path) -> tuple[int, list[str], list[str]]:
    """Cut ``source`` inside each of its data lines; return how the loader answers.

    Two cuts per line: in its middle, and just after its first non-blank character. Returns
    (number of cuts, accepted cuts, cuts refused with something else than a ValueError).
    """
    text = source.read_text(encoding='utf-8')
    accepted, other = [], []
    cuts = []
    for line in _data_lines(text):
        raw = text.splitlines()[line - 1]
        first = (len(raw) - len(raw.lstrip()) + 1) / len(raw)
        cuts += [(line, 0.5), (line, first)]
    for line, where in cuts:
        f = tmp_path / f'{source.stem}_cut_{line}{source.suffix}'
        cut = _cut_mid_line(text, line, where)
        f.write_text(cut, encoding='utf-8')
        try:
            fn(str(f))
        except ValueError as exc:
            assert f.name in str(exc), f'line {line}: refusal does not name the file: {exc}'
            assert '\n' not in str(exc) and len(str(exc)) <= MAX_MESSAGE, str(exc)[:200]
        except Exception as exc:  # noqa: B902 - what the user would see as a traceback
            other.append(f'line {line} ({cut.splitlines()[-1].strip()!r}): '
                         f'{type(exc).__name__}: {exc}')
        else:
            accepted.append(f'line {line} ({cut.splitlines()[-1].strip()!r})')
        f.unlink()
    return len(cuts), accepted, other


def test_profile_cut_mid_line_is_refused_with_a_value_error(tmp_path):
    n, accepted, other = _sweep_cuts(_load_profile, PROFILE, tmp_path)
    print(f'\nprofile cut mid-line: {n} cuts, {len(accepted)} accepted, {len(other)} other '
          f'exception(s): {other[:3]}', file=sys.stderr)
    assert not accepted, accepted
    assert not other, other


def test_profile_channel_given_as_a_scalar_is_refused_with_a_value_error(tmp_path):
    """What the cut above hits, written out: ``channels: {force: w}``."""
    f = tmp_path / 'scalar_channel.yaml'
    f.write_text('profile:\n  channels:\n    force: w\n', encoding='utf-8')
    refusal(_load_profile, f, key='force')


@pytest.mark.parametrize('loader', ['profile', 'plant', 'contact'])
def test_binary_yaml_is_refused_naming_the_file(tmp_path, loader):
    from flap_force_sim.contact import ContactParams
    from flap_force_sim.params import PlantParams
    fn = {'profile': _load_profile, 'plant': PlantParams.from_yaml,
          'contact': ContactParams.from_yaml}[loader]
    f = tmp_path / f'garbage_{loader}.yaml'
    f.write_bytes(b'mass: \xff\xfe\x80 3.0\n' + bytes(range(128, 256)) * 16)
    refusal(fn, f)


def test_oversized_profile_line_is_refused_shortly(tmp_path):
    """A 10 MB key line: refused, naming the file and the line, in a short message."""
    text = PROFILE.read_text(encoding='utf-8')
    f = tmp_path / 'big_key.yaml'
    f.write_text(text + 'k' * 10_000_000 + '\n', encoding='utf-8')
    refusal(_load_profile, f, line=text.count('\n') + 1)


# =========================================================================== plant / contact YAML
def _plant_from_yaml(path):
    from flap_force_sim.params import PlantParams
    return PlantParams.from_yaml(path)


def _contact_from_yaml(path):
    from flap_force_sim.contact import ContactParams
    return ContactParams.from_yaml(path)


def _plant_with(old: str, new: str) -> str:
    text = PLANT_YAML.read_text(encoding='utf-8')
    assert old in text, old
    return text.replace(old, new, 1)


MALFORMED_PLANT = {
    # name: (loader, text, line, key)
    'unclosed_list': ('plant', 'mass: [1, 2\n', 1, None),
    'tab_indent': ('plant', 'mass: 3.0\n\tbore: 0.02\n', 2, None),
    'top_level_list': ('plant', '- 1\n', None, 'expected a mapping'),
    'string_value': ('plant', _plant_with('mass: 3.0', 'mass: heavy'), None, 'mass'),
    'nan_value': ('plant', _plant_with('mass: 3.0', 'mass: .nan'), None, 'mass'),
    'negative_value': ('plant', _plant_with('mass: 3.0', 'mass: -1'), None, 'mass'),
    'zero_value': ('plant', _plant_with('bore: 0.02', 'bore: 0'), None, 'bore'),
    'unknown_key': ('plant', _plant_with('mass: 3.0', 'masss: 3.0'), None, 'masss'),
    'bad_contact_value': ('plant', 'contact:\n  damping_ratio: bad\n', None, 'damping_ratio'),
    'unknown_contact_key': ('plant', 'contact:\n  no_such: 1\n', None, 'no_such'),
    'contact_file_string': ('contact', 'E_grain: hard\n', None, 'E_grain'),
    'contact_file_unknown': ('contact', 'E_grian: 1.0\n', None, 'E_grian'),
    'contact_file_unclosed': ('contact', 'E_grain: {\n', 2, None),
}


@pytest.mark.parametrize('case', sorted(MALFORMED_PLANT))
def test_malformed_plant_or_contact_yaml_is_refused_naming_file_and_line_or_key(tmp_path, case):
    loader, text, line, key = MALFORMED_PLANT[case]
    f = tmp_path / f'{case}.yaml'
    f.write_text(text, encoding='utf-8')
    fn = _plant_from_yaml if loader == 'plant' else _contact_from_yaml
    refusal(fn, f, line=line, key=key)


def test_plant_yaml_cut_inside_a_key_is_refused_naming_the_line(tmp_path):
    text = PLANT_YAML.read_text(encoding='utf-8')
    line = text[:text.index('mass: 3.0')].count('\n') + 1
    f = tmp_path / 'cut_in_key.yaml'
    f.write_text(text[:text.index('mass: 3.0') + 3], encoding='utf-8')
    refusal(_plant_from_yaml, f, line=line)


@pytest.mark.parametrize('source', ['plant', 'contact'])
def test_plant_or_contact_yaml_cut_mid_line_is_refused(tmp_path, source):
    fn, src = ((_plant_from_yaml, PLANT_YAML) if source == 'plant'
               else (_contact_from_yaml, CONTACT_YAML))
    n, accepted, other = _sweep_cuts(fn, src, tmp_path)
    print(f'\n{src.name} cut mid-line: {n} cuts, {len(accepted)} accepted, {len(other)} other '
          f'exception(s)', file=sys.stderr)
    assert not other, other
    assert not accepted, f'{len(accepted)} of {n} cuts accepted: {accepted[:3]}'


def test_oversized_plant_yaml_line_is_refused_shortly(tmp_path):
    text = PLANT_YAML.read_text(encoding='utf-8')
    f = tmp_path / 'big_key.yaml'
    f.write_text(text + 'k' * 10_000_000 + '\n', encoding='utf-8')
    refusal(_plant_from_yaml, f, line=text.count('\n') + 1)


# =========================================================================== setpoint node (ROS)
@pytest.mark.ros
def test_setpoint_node_refuses_a_bad_path_file_and_keeps_its_path(ros_context, tmp_path):
    """``path_file`` set at run time to malformed, cut and missing files: refused, path kept."""
    import ros_helpers
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

    from flap_force_control.nodes.setpoint_node import SetpointGenerator
    from flap_force_msgs.msg import ForceSetpoint

    good = tmp_path / 'good.csv'
    good.write_text(SAMPLE_PATH.read_text(encoding='utf-8'), encoding='utf-8')
    bad = {
        'malformed': ('x,y,z\n0,0,0\n1,0,0\n1,abc,0\n2,0,0\n3,0,0\n', 4),
        'cut_mid_line': (_cut_mid_line(good.read_text(encoding='utf-8'), 200, 0.1), 200),
        'binary': (bytes(range(256)) * 8, 0),
    }
    executor = SingleThreadedExecutor(context=ros_context)
    gen = SetpointGenerator(context=ros_context,
                            parameter_overrides=[Parameter('path_file', value=str(good))])
    probe = Node('path_probe', context=ros_context)
    executor.add_node(gen)
    executor.add_node(probe)
    got = []
    probe.create_subscription(
        ForceSetpoint, 'force_setpoint', got.append,
        QoSProfile(depth=10, reliability=QoSReliabilityPolicy.BEST_EFFORT,
                   durability=QoSDurabilityPolicy.VOLATILE))
    try:
        assert ros_helpers.spin_until(executor, lambda: len(got) > 3, 10.0), 'no setpoints'
        path_before = gen.build.path
        assert gen.build.path_file == str(good)
        tried = refused = 0
        for name, (content, line) in bad.items():
            f = tmp_path / f'{name}.csv'
            (f.write_bytes if isinstance(content, bytes) else f.write_text)(content)
            for target in (f, tmp_path / 'missing.csv'):
                tried += 1
                (r,) = gen.set_parameters([Parameter('path_file', value=str(target))])
                assert not r.successful, f'{target.name} accepted as path_file'
                assert target.name in r.reason and '\n' not in r.reason, r.reason
                if target == f:
                    assert re.search(rf':{line}:', r.reason), r.reason
                refused += 1
                assert gen.get_parameter('path_file').value == str(good)
                assert gen.build.path is path_before and gen.build.path_file == str(good)
        n = len(got)
        assert ros_helpers.spin_until(executor, lambda: len(got) > n + 3, 10.0), \
            'the setpoint generator stopped publishing after the refusals'
        print(f'\nsetpoint_generator path_file: refused {refused} of {tried} bad files, path '
              'kept, still publishing', file=sys.stderr)
        # control: a good file is taken
        other = tmp_path / 'other.csv'
        other.write_text(good.read_text(encoding='utf-8'), encoding='utf-8')
        (r,) = gen.set_parameters([Parameter('path_file', value=str(other))])
        assert r.successful, r.reason
        assert gen.build.path_file == str(other)
    finally:
        gen.destroy_node()
        probe.destroy_node()
        executor.shutdown()
    assert os.path.exists(good)
