"""The documentation says what the code does: parameter tables, shipped YAML, CI command, links."""
from __future__ import annotations

import re

import pytest

import ros_helpers

ROOT = ros_helpers.ROOT
README = ROOT / 'README.md'


def test_readme_parameter_tables_match_the_declarations():
    from flap_force_control.tools.param_docs import node_specs, table, update_text
    text = README.read_text()
    tables = {name: table(specs) for name, (_, specs) in node_specs().items()}
    for name in tables:
        assert f'<!-- params:{name} -->' in text, f'README has no table for {name}'
    assert update_text(text, tables) == text, \
        'README parameter tables are stale: python -m flap_force_control.tools.param_docs ' \
        '--update README.md'


@pytest.mark.parametrize('node', ['controller', 'metrics'])
def test_generated_config_matches_the_declarations(node):
    from flap_force_control.tools.param_docs import node_specs
    from flap_force_control.tools.param_yaml import load_flat
    pkg, specs = node_specs()[node]
    flat = load_flat(ROOT / 'src' / pkg / 'config' / f'{node}.yaml', node)
    assert set(flat) == {s.name for s in specs}
    for s in specs:
        value = flat[s.name]
        if isinstance(s.default, float):
            assert value == pytest.approx(s.default, rel=1e-12), s.name
        elif isinstance(s.default, list):
            assert [float(v) for v in value] == pytest.approx(s.default), s.name
        else:
            assert value == s.default, s.name


def test_ci_runs_the_readme_test_command():
    text = README.read_text()
    assert '| **tests** | `ros2_ws/run_tests` |' in text
    ci = (ROOT / '.ci' / 'run').read_text()
    assert re.search(r'^ros2_ws/run_tests\s*$', ci, re.M), ci


def test_readme_links_exist():
    text = README.read_text()
    links = re.findall(r'\]\(([^)#]+)\)', text)
    assert links
    missing = [link for link in links if not (ROOT / link).exists()]
    assert not missing, missing


def test_launch_file_compiles_and_names_installed_executables():
    """ros2launch is not on PyPI, so the launch file cannot run here; it must at least be valid
    Python and start only executables the packages install."""
    src = (ROOT / 'src' / 'flap_force_control' / 'launch' / 'cell.launch.py').read_text()
    compile(src, 'cell.launch.py', 'exec')
    for pkg, exe in re.findall(r"package='(\w+)', executable='(\w+)'", src):
        assert ros_helpers.executable(pkg, exe).exists(), (pkg, exe)
    for cfg in re.findall(r"'config' / '(\w+\.yaml)'", src):
        assert any((ROOT / 'src' / p / 'config' / cfg).is_file()
                   for p in ('flap_force_sim', 'flap_force_control')), cfg
