"""Bag tools without ROS: synthetic bags written with rosbags, analyze_bag, bad input, recovery."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flap_force_control.bagio import (
    CONTRACT_TYPES,
    BagError,
    BagWriter,
    make_typestore,
    open_reader,
    recover_mcap,
)
from flap_force_control.metrics import SETPOINT_HOLD_MAX, chattering_hf_rms, tracking_metrics
from flap_force_control.tools import analyze_bag as ab

# real ROS 2 bags, with their licence note
REAL_BAGS = Path(__file__).resolve().parent / 'data' / 'rosbag2'
T0_NS = 100 * 10**9
AMP = 0.5        # error amplitude [N]
F_ERR = 5.0      # error frequency [Hz]: whole periods in each 1 s segment
SRC = Path(__file__).resolve().parents[1] / 'src'


# ----------------------------------------------------------------------------- synthetic bags
def synthetic_run(duration=2.0, fs=1000.0):
    """Step 60 N -> 80 N at t = 1 s, force = reference + AMP sin(2 pi F_ERR t).

    Triangle command 4..6 V at 4 Hz (16 V/s total variation), every 10th command limited.
    """
    n = int(round(duration * fs))
    t = np.arange(n) / fs
    ref = np.where(t < 1.0, 60.0, 80.0)
    force = ref + AMP * np.sin(2 * np.pi * F_ERR * t)
    phase = (t * 4.0) % 1.0
    u = 6.0 - np.abs(2.0 * phase - 1.0) * 2.0
    limited = (np.arange(n) % 10) == 0
    return t, ref, force, u, limited


def write_bag(path, storage='mcap', topics=('force', 'force_setpoint', 'valve_command',
                                            'controller_state'),
              setpoint_every=10, force_override=None, arc_fn=None, stamp_fn=None,
              header_zero=False, **writer_kw):
    ts = make_typestore()
    T = ts.types
    H, V3 = T['std_msgs/msg/Header'], T['geometry_msgs/msg/Vector3']
    t, ref, force, u, limited = synthetic_run()
    if force_override is not None:
        force = force_override(t, force)
    w = BagWriter(Path(path), ts, storage=storage, **writer_kw)
    for name in topics:
        w.add_topic('/' + name, CONTRACT_TYPES[name])

    def ser(m):
        return ts.serialize_cdr(m, m.__msgtype__)

    for k in range(t.size):
        ns = T0_NS + k * 1_000_000
        hns = 0 if header_zero else (stamp_fn(k, ns) if stamp_fn else ns)
        hdr = H(stamp=T['builtin_interfaces/msg/Time'](sec=hns // 10**9, nanosec=hns % 10**9),
                frame_id='tool')
        if 'force_setpoint' in topics and k % setpoint_every == 0:
            w.write('/force_setpoint', ns, ser(T['flap_force_msgs/msg/ForceSetpoint'](
                header=hdr, force=float(ref[k]), force_rate=0.0, force_accel=0.0,
                arc_length=float(arc_fn(t[k])) if arc_fn else 0.0,
                curvature_radius=math.inf)))
        if 'force' in topics:
            w.write('/force', ns + 1000, ser(T['geometry_msgs/msg/WrenchStamped'](
                header=hdr, wrench=T['geometry_msgs/msg/Wrench'](
                    force=V3(x=0.0, y=0.0, z=float(force[k])), torque=V3(x=0.0, y=0.0, z=0.0)))))
        if 'valve_command' in topics:
            w.write('/valve_command', ns + 2000, ser(T['flap_force_msgs/msg/ValveCommand'](
                header=hdr, voltage=float(u[k]), limited=bool(limited[k]), safe_state=False,
                fault='')))
        if 'controller_state' in topics:
            e = float(force[k] - ref[k])
            w.write('/controller_state', ns + 3000, ser(T['flap_force_msgs/msg/ControllerState'](
                header=hdr, controller='afsmc', reference=float(ref[k]),
                measured=float(force[k]), error=e, error_rate=0.0, sliding_variable=20.0 * e,
                command_raw=float(u[k]) + (1.0 if limited[k] else 0.0), command=float(u[k]),
                f_hat=-100.0, g_hat=50.0, safe_state=False)))
    w.close()
    return t, ref, force, u, limited


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp('bags')
    out = {}
    for storage in ('mcap', 'sqlite3'):
        out[storage] = d / f'run_{storage}'
        write_bag(out[storage], storage)
    return out


def run_cli(*args):
    """analyze_bag in a subprocess: (status, stdout, stderr)."""
    env = {'PYTHONPATH': os.pathsep.join(str(SRC / p)
                                         for p in ('flap_force_control', 'flap_force_common')),
           'PATH': '/usr/bin:/bin',
           'MPLBACKEND': 'Agg'}
    p = subprocess.run([sys.executable, '-m', 'flap_force_control.tools.analyze_bag',
                        *map(str, args)],
                       capture_output=True, text=True, env=env, timeout=120)
    return p.returncode, p.stdout, p.stderr


def run_main(*args):
    """analyze_bag.main in this process: (status, stdout, stderr)."""
    import contextlib
    import io
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = ab.main([str(a) for a in args])
    return status, out.getvalue(), err.getvalue()


# ----------------------------------------------------------------------------- exact metrics
@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_synthetic_bag_exact_metrics(bags, storage):
    res = ab.analyze_bag(bags[storage])
    t, ref, force, u, limited = synthetic_run()
    m = res.metrics
    assert m.samples == t.size
    np.testing.assert_allclose(m.rms_error, AMP / math.sqrt(2), rtol=1e-9)
    np.testing.assert_allclose(m.max_abs_error, AMP, rtol=1e-6)
    np.testing.assert_allclose(m.mean_abs_error, 2 * AMP / math.pi, rtol=1e-3)
    np.testing.assert_allclose(m.chattering_tv, 16.0, rtol=2e-3)   # 4 V per period, 4 Hz
    np.testing.assert_allclose(m.saturation_fraction, 0.1)
    # the same numbers as the core on the original arrays
    core = tracking_metrics(t, ref, force, u, limited, settle_time=0.5)
    for key in ('mean_abs_error', 'mean_abs_error_settled', 'rms_error', 'max_abs_error',
                'chattering_tv', 'chattering_hf_rms', 'saturation_fraction', 'duration_s'):
        np.testing.assert_allclose(getattr(m, key), getattr(core, key), rtol=1e-9, err_msg=key)
    assert res.controller == 'afsmc'


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_segments_from_setpoint_steps(bags, storage):
    res = ab.analyze_bag(bags[storage])
    segs = res.to_dict()['segments']
    assert [s['kind'] for s in segs] == ['start', 'step']
    np.testing.assert_allclose([s['t_start'] for s in segs], [0.0, 1.0], atol=1e-5)
    np.testing.assert_allclose([s['reference'] for s in segs], [60.0, 80.0])
    for s in segs:
        assert s['samples'] == 1000
        np.testing.assert_allclose(s['rms_error'], AMP / math.sqrt(2), rtol=1e-9)
        np.testing.assert_allclose(s['saturation_fraction'], 0.1)


def test_command_falls_back_to_controller_state(tmp_path):
    write_bag(tmp_path / 'b', topics=('force', 'force_setpoint', 'controller_state'))
    m = ab.analyze_bag(tmp_path / 'b').metrics
    t, ref, force, u, limited = synthetic_run()
    np.testing.assert_allclose(m.chattering_tv, tracking_metrics(t, ref, force, u).chattering_tv,
                               rtol=1e-9)
    np.testing.assert_allclose(m.saturation_fraction, 0.1)   # command != command_raw
    np.testing.assert_allclose(m.chattering_hf_rms, chattering_hf_rms(t, u), rtol=1e-9)


def test_without_command_chattering_is_null(tmp_path):
    write_bag(tmp_path / 'b', topics=('force', 'force_setpoint'))
    d = ab.analyze_bag(tmp_path / 'b').to_dict()
    assert d['chattering_tv'] is None and d['saturation_fraction'] is None
    np.testing.assert_allclose(d['rms_error'], AMP / math.sqrt(2), rtol=1e-9)


def test_non_finite_force_samples_are_skipped_and_counted(tmp_path):
    def spoil(t, f):
        f = f.copy()
        f[[5, 700]] = np.nan
        return f
    write_bag(tmp_path / 'b', topics=('force', 'force_setpoint'), force_override=spoil)
    res = ab.analyze_bag(tmp_path / 'b')
    assert res.skipped_non_finite == 2
    assert res.metrics.samples == 1998


def test_streaming_chunks_do_not_change_result(bags, monkeypatch):
    whole = ab.analyze_bag(bags['mcap']).metrics
    monkeypatch.setattr(ab, 'CHUNK', 37)
    chunked = ab.analyze_bag(bags['mcap']).metrics
    np.testing.assert_allclose(np.array(list(chunked.to_dict().values()), float),
                               np.array(list(whole.to_dict().values()), float), rtol=1e-9)


def test_path_segments_from_arc_length(tmp_path):
    def arc(t):   # path from 0.5 s to 1.5 s, 100 mm/s
        return 1.0 + 100.0 * (t - 0.5) if 0.5 <= t < 1.5 else 0.0
    write_bag(tmp_path / 'b', topics=('force', 'force_setpoint'), arc_fn=arc)
    segs = ab.analyze_bag(tmp_path / 'b').to_dict()['segments']
    assert [s['kind'] for s in segs] == ['start', 'path', 'step', 'hold']
    np.testing.assert_allclose([s['t_start'] for s in segs], [0.0, 0.5, 1.0, 1.5], atol=1e-5)
    assert [s['samples'] for s in segs] == [500, 500, 500, 500]
    np.testing.assert_allclose(segs[1]['arc_length_start'], 1.0)
    np.testing.assert_allclose(segs[2]['arc_length_end'], 100.0, atol=1e-9)


def test_sparse_sine_setpoint_is_one_segment(tmp_path):
    # 70 + 60 sin(pi t) published at 10 Hz with its derivatives: no spurious steps, although
    # consecutive setpoints differ by up to 19 N
    ts = make_typestore()
    T = ts.types
    H = T['std_msgs/msg/Header']
    w = BagWriter(tmp_path / 'b', ts)
    w.add_topic('/force', CONTRACT_TYPES['force'])
    w.add_topic('/force_setpoint', CONTRACT_TYPES['force_setpoint'])
    V3 = T['geometry_msgs/msg/Vector3']
    for k in range(2000):
        ns = T0_NS + k * 1_000_000
        t = k * 1e-3
        hdr = H(stamp=T['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9),
                frame_id='')
        if k % 100 == 0:
            sp = T['flap_force_msgs/msg/ForceSetpoint'](
                header=hdr, force=70 + 60 * math.sin(math.pi * t),
                force_rate=60 * math.pi * math.cos(math.pi * t),
                force_accel=-60 * math.pi ** 2 * math.sin(math.pi * t), arc_length=0.0,
                curvature_radius=math.inf)
            w.write('/force_setpoint', ns, ts.serialize_cdr(sp, sp.__msgtype__))
        m = T['geometry_msgs/msg/WrenchStamped'](header=hdr, wrench=T['geometry_msgs/msg/Wrench'](
            force=V3(x=0.0, y=0.0, z=70 + 60 * math.sin(math.pi * t)),
            torque=V3(x=0.0, y=0.0, z=0.0)))
        w.write('/force', ns, ts.serialize_cdr(m, m.__msgtype__))
    w.close()
    segs = ab.analyze_bag(tmp_path / 'b').to_dict()['segments']
    assert [s['kind'] for s in segs] == ['start']
    # the 3rd-order remainder (up to 60 pi^3 dt^3 / 6 = 0.31 N) does exceed a 0.1 N threshold
    assert len(ab.analyze_bag(tmp_path / 'b', ab.AnalysisOptions(step_threshold=0.1)).segments) > 1


def test_out_of_order_stamps_are_skipped_and_counted(tmp_path):
    def swap(k, ns):   # samples 100 and 101 swap their stamps
        return ns + 1_000_000 if k == 100 else ns - 1_000_000 if k == 101 else ns
    write_bag(tmp_path / 'b', topics=('force', 'force_setpoint'), stamp_fn=swap,
              setpoint_every=7)
    res = ab.analyze_bag(tmp_path / 'b')
    assert res.skipped_out_of_order >= 1
    assert res.metrics.samples == 2000 - res.skipped_out_of_order


def test_receive_time_source_for_unstamped_messages(tmp_path, bags):
    write_bag(tmp_path / 'b', header_zero=True)
    ref = ab.analyze_bag(bags['mcap']).metrics
    got = ab.analyze_bag(tmp_path / 'b', ab.AnalysisOptions(time_source='receive')).metrics
    assert got.samples == ref.samples
    for key in ('mean_abs_error', 'rms_error', 'max_abs_error', 'chattering_tv',
                'saturation_fraction'):
        np.testing.assert_allclose(getattr(got, key), getattr(ref, key), rtol=1e-5, err_msg=key)
    with pytest.raises(ValueError, match='time_source'):
        ab.AnalysisOptions(time_source='wall')


def test_wrong_force_type_is_refused(tmp_path):
    ts = make_typestore()
    w = BagWriter(tmp_path / 'b', ts)
    w.add_topic('/force', 'std_msgs/msg/Float64')
    w.add_topic('/force_setpoint', CONTRACT_TYPES['force_setpoint'])
    F = ts.types['std_msgs/msg/Float64']
    w.write('/force', 1, ts.serialize_cdr(F(data=1.0), F.__msgtype__))
    w.close()
    with pytest.raises(BagError, match='topic /force has type std_msgs/msg/Float64, expected '
                                       'geometry_msgs/msg/WrenchStamped'):
        ab.analyze_bag(tmp_path / 'b')


# ----------------------------------------------------------------------------- CLI outputs
def test_cli_json_plots_report(bags, tmp_path):
    js, plots, report = tmp_path / 'r.json', tmp_path / 'plots', tmp_path / 'r.html'
    status, out, err = run_main(bags['mcap'], bags['sqlite3'], '--json', js, '--plots', plots,
                                '--report', report, '--max-plot-points', 500)
    assert status == 0, err
    assert 'mean|e| [N]' in out and 'run_mcap' in out and 'run_sqlite3' in out
    data = json.loads(js.read_text())
    assert [Path(b['path']).name for b in data['bags']] == ['run_mcap', 'run_sqlite3']
    for b in data['bags']:
        for key in ('path', 'duration_s', 'samples', 'mean_abs_error', 'rms_error',
                    'max_abs_error', 'chattering_tv', 'saturation_fraction', 'segments'):
            assert key in b, key
        np.testing.assert_allclose(b['rms_error'], AMP / math.sqrt(2), rtol=1e-9)
        assert len(b['segments']) == 2
    names = sorted(p.name for p in plots.iterdir())
    assert names == ['error.png', 'fuzzy_estimates.png', 'reference_force.png',
                     'sliding_variable.png', 'valve_command.png']
    for p in plots.iterdir():
        assert p.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    page = report.read_text()
    assert page.count('src="data:image/png;base64,') == 5
    assert 'http' not in page.replace('http-equiv', '')   # self-contained
    assert '<table>' in page and 'run_sqlite3' in page


def test_bare_storage_file_opens(bags):
    res = ab.analyze_bag(bags['mcap'] / 'run_mcap_0.mcap')
    assert res.metrics.samples == 2000


# ----------------------------------------------------------------------------- real ROS 2 bags
def _real(name):
    p = REAL_BAGS / name
    assert p.exists(), f'real ROS 2 test bags missing: {p}'
    return p


@pytest.mark.parametrize('name', ['talker_mcap', 'talker_sqlite3', 'talker_mcap/talker.mcap',
                                  'talker_sqlite3/talker.db3'])
def test_real_bags_open_and_are_refused_for_missing_topics(name):
    path = _real(name)
    reader = open_reader(path)
    try:
        assert {'/topic', '/rosout'} <= set(reader.topics)
        n = 0
        texts = []
        for conn, _, raw in reader.messages():
            n += 1
            if conn.topic == '/topic':
                texts.append(reader.deserialize(raw, conn.msgtype).data)
        assert n == 20
        assert len(texts) == 10 and texts == [f'Hello, world! {k}' for k in range(10)], texts[:2]
    finally:
        reader.close()
    if name == 'talker_mcap':        # once through the real executable path
        status, out, err = run_cli(path)
    else:
        status, out, err = run_main(path)
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert 'lacks the needed topic(s) force, force_setpoint' in lines[0]
    assert 'topics in the bag: /parameter_events, /rosout, /topic' in lines[0]


# ----------------------------------------------------------------------------- bad input
def _truncate(p: Path, frac=0.5):
    data = p.read_bytes()
    p.write_bytes(data[:int(len(data) * frac)])


def _bad_cases(tmp_path, bags):
    text = tmp_path / 'notes.txt'
    text.write_text('not a bag\n')
    empty_dir = tmp_path / 'empty'
    empty_dir.mkdir()
    fake_mcap = tmp_path / 'fake.mcap'
    fake_mcap.write_bytes(b'hello world, no mcap here' * 10)
    fake_db3 = tmp_path / 'fake.db3'
    fake_db3.write_bytes(b'SQLite format 3\x00' + b'\x00' * 50)
    tr_m = tmp_path / 'trunc_mcap'
    shutil.copytree(bags['mcap'], tr_m)
    _truncate(tr_m / 'run_mcap_0.mcap')
    tr_s = tmp_path / 'trunc_sqlite3'
    shutil.copytree(bags['sqlite3'], tr_s)
    _truncate(tr_s / 'run_sqlite3_0.db3')
    bad_yaml = tmp_path / 'bad_yaml'
    shutil.copytree(bags['mcap'], bad_yaml)
    (bad_yaml / 'metadata.yaml').write_text('rosbag2_bagfile_information: [oops\n')
    no_file = tmp_path / 'no_file'
    shutil.copytree(bags['mcap'], no_file)
    (no_file / 'run_mcap_0.mcap').unlink()
    return {
        'missing path': (tmp_path / 'nope', 'no such file or directory'),
        'text file': (text, 'not a rosbag2 bag'),
        'empty directory': (empty_dir, 'no metadata.yaml'),
        'fake mcap': (fake_mcap, 'cannot open bag'),
        'fake db3': (fake_db3, 'cannot open bag'),
        'truncated mcap': (tr_m, 'cannot open bag'),
        'truncated sqlite3': (tr_s, 'malformed'),
        'corrupt metadata': (bad_yaml, 'cannot open bag'),
        'storage file missing': (no_file, 'cannot open bag'),
    }


BAD = ['missing path', 'text file', 'empty directory', 'fake mcap', 'fake db3', 'truncated mcap',
       'truncated sqlite3', 'corrupt metadata', 'storage file missing']


@pytest.mark.parametrize('case', BAD)
def test_bad_input_exit_2_one_line(tmp_path, bags, case):
    path, needle = _bad_cases(tmp_path, bags)[case]
    with pytest.raises(BagError, match=needle):
        ab.analyze_bag(path)
    assert ab.main(['-q', str(path)]) == 2


@pytest.mark.parametrize('case', BAD)
def test_bad_input_prints_one_line(tmp_path, bags, capsys, case):
    path, needle = _bad_cases(tmp_path, bags)[case]
    assert ab.main([str(path)]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith('analyze_bag: '), err


def test_bad_input_cli_subprocess(tmp_path, bags):
    path, needle = _bad_cases(tmp_path, bags)['truncated mcap']
    status, out, err = run_cli(path)
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err


def test_bag_without_setpoint_lists_topics(tmp_path):
    write_bag(tmp_path / 'b', topics=('force', 'valve_command'))
    with pytest.raises(BagError, match=r'lacks the needed topic\(s\) force_setpoint; topics in '
                                       r'the bag: /force, /valve_command'):
        ab.analyze_bag(tmp_path / 'b')


def test_namespaces_select_and_ambiguity_is_named(tmp_path):
    ts = make_typestore()
    src = tmp_path / 'src'
    write_bag(src, topics=('force', 'force_setpoint'))
    # the same data under two namespaces
    w = BagWriter(tmp_path / 'two', ts)
    r = open_reader(src)
    try:
        for ns in ('/cell1', '/cell2'):
            for c in r.connections:
                w.add_topic(ns + c.topic, c.msgtype)
        for c, t, raw in r.messages():
            for ns in ('/cell1', '/cell2'):
                w.write(ns + c.topic, t, raw)
    finally:
        r.close()
    w.close()
    with pytest.raises(BagError, match='several topics match force: /cell1/force, /cell2/force; '
                                       'choose one with --namespace'):
        ab.analyze_bag(tmp_path / 'two')
    got = ab.analyze_bag(tmp_path / 'two', ab.AnalysisOptions(namespace='cell2'))
    assert got.topics == {'/cell2/force': CONTRACT_TYPES['force'],
                          '/cell2/force_setpoint': CONTRACT_TYPES['force_setpoint']}
    np.testing.assert_allclose(got.metrics.rms_error, AMP / math.sqrt(2), rtol=1e-9)


def test_bag_with_empty_force_topic(tmp_path):
    write_bag(tmp_path / 'b', topics=('force_setpoint',))
    ts = make_typestore()
    # add an empty /force connection by writing a bag that declares it but never writes
    w = BagWriter(tmp_path / 'c', ts)
    w.add_topic('/force', CONTRACT_TYPES['force'])
    w.add_topic('/force_setpoint', CONTRACT_TYPES['force_setpoint'])
    w.close()
    with pytest.raises(BagError, match='has no messages'):
        ab.analyze_bag(tmp_path / 'c')


def test_bad_options_exit_2():
    assert ab.main(['--settle-time', '-1', 'x']) == 2


# ----------------------------------------------------------------------------- writer
@pytest.mark.parametrize('storage, ext', [('mcap', '.mcap'), ('sqlite3', '.db3')])
def test_split_by_duration_names_and_contents(tmp_path, bags, storage, ext):
    write_bag(tmp_path / 'split', storage, max_bag_duration=0.5)
    names = sorted(p.name for p in (tmp_path / 'split').iterdir())
    assert names == ['metadata.yaml'] + [f'split_{i}{ext}' for i in range(4)]
    import yaml
    info = yaml.safe_load((tmp_path / 'split' / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == [f'split_{i}{ext}' for i in range(4)]
    assert info['message_count'] == sum(f['message_count'] for f in info['files']) == 2000 * 3 + 200
    whole = ab.analyze_bag(bags[storage]).metrics
    split = ab.analyze_bag(tmp_path / 'split').metrics
    np.testing.assert_allclose(np.array(list(split.to_dict().values()), float),
                               np.array(list(whole.to_dict().values()), float), rtol=1e-12)


def test_split_by_size(tmp_path):
    write_bag(tmp_path / 's', topics=('force',), max_bag_size=40_000)
    files = sorted((tmp_path / 's').glob('*.mcap'))
    assert len(files) >= 3
    r = open_reader(tmp_path / 's')
    try:
        assert r.message_count == 2000
    finally:
        r.close()


def test_writer_refuses_existing_and_unknown(tmp_path):
    ts = make_typestore()
    (tmp_path / 'x').mkdir()
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path / 'x', ts)
    w = BagWriter(tmp_path / 'y', ts)
    with pytest.raises(BagError, match='unknown to the type store'):
        w.add_topic('/a', 'nope_msgs/msg/Nope')
    with pytest.raises(BagError, match='not declared'):
        w.write('/a', 1, b'')
    with pytest.raises(BagError, match="storage must be 'mcap' or 'sqlite3'"):
        BagWriter(tmp_path / 'z', ts, storage='rosbag1')
    w.close()
    r = open_reader(tmp_path / 'y')      # an empty bag is still a valid bag
    try:
        assert r.message_count == 0
    finally:
        r.close()


def test_embedded_definitions_let_a_plain_jazzy_reader_decode(bags):
    from rosbags.typesys import Stores, get_typestore
    r = open_reader(bags['mcap'], typestore=get_typestore(Stores.EMPTY))
    try:
        conn = next(c for c in r.connections if c.topic == '/force_setpoint')
        assert conn.msgdef.data and conn.digest.startswith('RIHS01_')
        _, _, raw = next(r.messages(connections=[conn]))
        assert r.deserialize(raw, conn.msgtype).force == 60.0
    finally:
        r.close()


# ----------------------------------------------------------------------------- crash recovery
def _killed_writer(tmp_path, storage):
    """Return a writer that flushed 100 of 150 messages and then 'died' (never closed)."""
    ts = make_typestore()
    F = ts.types['std_msgs/msg/Float64']
    w = BagWriter(tmp_path / 'crash', ts, storage=storage, flush_period=0)
    w.add_topic('/x', 'std_msgs/msg/Float64')
    for k in range(150):
        if k == 100:
            w.flush()
        w.write('/x', 10**9 + k, ts.serialize_cdr(F(data=float(k)), F.__msgtype__))
    ext = '.mcap' if storage == 'mcap' else '.db3'
    live = tmp_path / 'crash' / 'crash_0' / f'crash_0{ext}'
    assert live.exists()
    snap = tmp_path / f'snapshot{ext}'
    shutil.copy(live, snap)   # the file as a SIGKILL would leave it
    return snap


def test_recover_mcap_after_kill(tmp_path):
    snap = _killed_writer(tmp_path, 'mcap')
    with pytest.raises(BagError, match='cannot open bag'):
        open_reader(snap)                      # no summary, no footer
    assert recover_mcap(snap, tmp_path / 'rec') == 100
    r = open_reader(tmp_path / 'rec')
    try:
        vals = [r.deserialize(raw, c.msgtype).data for c, _, raw in r.messages()]
    finally:
        r.close()
    assert vals == [float(k) for k in range(100)]


def test_recover_cli(tmp_path):
    snap = _killed_writer(tmp_path, 'mcap')
    env = {'PYTHONPATH': str(SRC / 'flap_force_control'), 'PATH': '/usr/bin:/bin'}
    p = subprocess.run([sys.executable, '-m', 'flap_force_control.bagio', 'recover', str(snap),
                        str(tmp_path / 'rec')], capture_output=True, text=True, env=env)
    assert p.returncode == 0 and 'recovered 100 message(s)' in p.stdout, p.stderr
    p = subprocess.run([sys.executable, '-m', 'flap_force_control.bagio', 'recover',
                        str(tmp_path / 'nothing.mcap'), str(tmp_path / 'rec2')],
                       capture_output=True, text=True, env=env)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1


def test_sqlite_commits_survive_kill(tmp_path):
    snap = _killed_writer(tmp_path, 'sqlite3')
    r = open_reader(snap)                        # bare .db3: committed rows are there
    try:
        vals = [r.deserialize(raw, c.msgtype).data for c, _, raw in r.messages()]
    finally:
        r.close()
    assert vals == [float(k) for k in range(100)]


def test_recover_refuses_non_mcap(tmp_path):
    p = tmp_path / 'x.mcap'
    p.write_bytes(b'nope')
    with pytest.raises(BagError, match='not an mcap file'):
        recover_mcap(p, tmp_path / 'out')


@pytest.mark.parametrize('start, end', [(0.5005, None), (None, 1.2005), (0.2505, 1.7505)])
def test_time_range_matches_the_core_on_the_same_samples(bags, start, end):
    t, ref, force, u, limited = synthetic_run()
    res = ab.analyze_bag(bags['mcap'], ab.AnalysisOptions(start=start, end=end))
    keep = np.ones(t.size, bool)
    if start is not None:
        keep &= t - t[0] >= start   # bounds between samples: no rounding question at the edge
    if end is not None:
        keep &= t - t[0] <= end
    core = tracking_metrics(t[keep], ref[keep], force[keep], u[keep], limited[keep],
                            settle_time=0.5)
    m = res.metrics
    assert m.samples == int(keep.sum())
    for key in ('mean_abs_error', 'rms_error', 'max_abs_error', 'chattering_tv',
                'saturation_fraction'):
        np.testing.assert_allclose(getattr(m, key), getattr(core, key), rtol=1e-6, err_msg=key)


def test_bad_time_range_is_refused():
    with pytest.raises(ValueError, match='end .* must be after start'):
        ab.AnalysisOptions(start=2.0, end=1.0)
    assert run_main('--start', 'nan', 'x')[0] == 2


def test_gaps_in_the_record_along_a_path_are_not_steps(tmp_path):
    """A starved recorder keeps every few setpoints: the path stays one segment."""
    ts = make_typestore()
    T = ts.types
    H = T['std_msgs/msg/Header']
    V3 = T['geometry_msgs/msg/Vector3']
    w = BagWriter(tmp_path / 'b', ts)
    w.add_topic('/force', CONTRACT_TYPES['force'])
    w.add_topic('/force_setpoint', CONTRACT_TYPES['force_setpoint'])

    def force(t):   # a leading edge: 35 -> 10 -> 127 N within a second
        return 35.0 - 25.0 * min(t, 0.3) / 0.3 + (117.0 * min(t - 0.3, 0.7) / 0.7 if t > 0.3 else 0)

    # a 200 Hz stream with what a starved recorder leaves of it: two 150 ms gaps on the flanks,
    # then every other setpoint
    kept = {k for k in range(0, 2000, 5)
            if not (200 <= k < 350 or 500 <= k < 650 or (800 <= k < 1000 and k % 10))}
    for k in range(2000):
        ns = T0_NS + k * 1_000_000
        t = k * 1e-3
        stamp = T['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)
        if k in kept:
            sp = T['flap_force_msgs/msg/ForceSetpoint'](
                header=H(stamp=stamp, frame_id=''), force=force(t), force_rate=0.0,
                force_accel=0.0, arc_length=1.0 + 50.0 * t, curvature_radius=math.inf)
            w.write('/force_setpoint', ns, ts.serialize_cdr(sp, sp.__msgtype__))
        m = T['geometry_msgs/msg/WrenchStamped'](
            header=H(stamp=stamp, frame_id=''), wrench=T['geometry_msgs/msg/Wrench'](
                force=V3(x=0.0, y=0.0, z=force(t)), torque=V3(x=0.0, y=0.0, z=0.0)))
        w.write('/force', ns, ts.serialize_cdr(m, m.__msgtype__))
    w.close()
    segs = ab.analyze_bag(tmp_path / 'b').to_dict()['segments']
    assert [s['kind'] for s in segs] == ['start'], [(s['kind'], s['t_start']) for s in segs]
    assert segs[0]['samples'] == 2000


# ----------------------------------------------------------------------------- setpoint hold
RAMP_RATE = 500.0    # [N/s] at t = 0: a leading edge's flank
RAMP_ACCEL = 200.0   # [N/s^2]


def _ramp(t):
    """Setpoint force along the ramp [N], its rate [N/s] and acceleration [N/s^2] at t [s]."""
    return (40.0 + RAMP_RATE * t + 0.5 * RAMP_ACCEL * t * t, RAMP_RATE + RAMP_ACCEL * t,
            RAMP_ACCEL)


def write_ramp_bag(path, nan_rate_at=None):
    """1 s of a ramp: setpoints at 200 Hz with their derivatives, force at 1 kHz on the ramp.

    ``nan_rate_at``: index of a setpoint published with a NaN force_rate.
    """
    ts = make_typestore()
    T = ts.types
    H, V3 = T['std_msgs/msg/Header'], T['geometry_msgs/msg/Vector3']
    w = BagWriter(Path(path), ts)
    w.add_topic('/force', CONTRACT_TYPES['force'])
    w.add_topic('/force_setpoint', CONTRACT_TYPES['force_setpoint'])
    for k in range(1000):
        ns = T0_NS + k * 1_000_000
        hdr = H(stamp=T['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9),
                frame_id='tool')
        f, df, ddf = _ramp(k * 1e-3)
        if k % 5 == 0:
            if k // 5 == nan_rate_at:
                df = math.nan
            sp = T['flap_force_msgs/msg/ForceSetpoint'](
                header=hdr, force=f, force_rate=df, force_accel=ddf, arc_length=0.0,
                curvature_radius=math.inf)
            w.write('/force_setpoint', ns, ts.serialize_cdr(sp, sp.__msgtype__))
        m = T['geometry_msgs/msg/WrenchStamped'](header=hdr, wrench=T['geometry_msgs/msg/Wrench'](
            force=V3(x=0.0, y=0.0, z=f), torque=V3(x=0.0, y=0.0, z=0.0)))
        w.write('/force', ns + 1000, ts.serialize_cdr(m, m.__msgtype__))
    w.close()


def _ramp_reference(hold_max):
    """Return t [s], the reference as the controller carries the setpoints [N], the force [N]."""
    t = np.arange(1000) * 1e-3
    t_sp = (np.arange(1000) // 5) * 5e-3
    age = np.minimum(t - t_sp, hold_max)
    f, df, ddf = _ramp(t_sp)
    return t, f + df * age + 0.5 * ddf * age * age, _ramp(t)[0]


def _largest_lag(hold_max):
    """Return the error 4 ms after the last setpoint (t = 0.995 s), the age clipped [N]."""
    a, h = 0.004, hold_max
    return _ramp(0.995)[1] * (a - h) + 0.5 * RAMP_ACCEL * (a * a - h * h)


@pytest.mark.parametrize('hold_max', [None, 0.0, 0.002, 0.02])
def test_ramp_setpoint_is_held_with_its_derivatives(tmp_path, hold_max):
    """The force follows a 200 Hz ramp setpoint exactly: ~0 error as the controller holds it.

    Zero-order (hold_max 0, the former measure) the error is rate x age (ages 0-4 ms), up to
    2.8 N here at 700 N/s; an age clipped at hold_max leaves about rate x (age - hold_max).
    """
    write_ramp_bag(tmp_path / 'b')
    opts = ab.AnalysisOptions() if hold_max is None else ab.AnalysisOptions(
        setpoint_hold_max=hold_max)
    res = ab.analyze_bag(tmp_path / 'b', opts)
    t, r, y = _ramp_reference(SETPOINT_HOLD_MAX if hold_max is None else hold_max)
    core = tracking_metrics(t, r, y, settle_time=0.5)
    m = res.metrics
    assert m.samples == 1000 and res.skipped_non_finite == 0
    for key in ('mean_abs_error', 'mean_abs_error_settled', 'rms_error', 'max_abs_error'):
        np.testing.assert_allclose(getattr(m, key), getattr(core, key), rtol=1e-9, atol=1e-9,
                                   err_msg=key)
    if hold_max is None or hold_max == 0.02:
        assert m.max_abs_error < 1e-9, m       # the reference the controller follows: exact
    else:   # the lag at the largest age, 4 ms, after the last setpoint, the age clipped
        np.testing.assert_allclose(m.max_abs_error, _largest_lag(hold_max), rtol=1e-9)
    segs = res.to_dict()['segments']
    assert [s['kind'] for s in segs] == ['start']   # a ramp with its derivatives: no steps
    np.testing.assert_allclose(segs[0]['max_abs_error'], m.max_abs_error, rtol=1e-12, atol=1e-12)


def test_ramp_cli_setpoint_hold_max(tmp_path):
    write_ramp_bag(tmp_path / 'b')
    figures = {}
    for hold in ('0', '0.02'):
        js = tmp_path / f'{hold}.json'
        status, out, err = run_main(tmp_path / 'b', '--setpoint-hold-max', hold, '--json', js,
                                    '-q')
        assert status == 0, err
        figures[hold] = json.loads(js.read_text())['bags'][0]
    assert figures['0.02']['max_abs_error'] < 1e-9
    np.testing.assert_allclose(figures['0']['max_abs_error'], _largest_lag(0.0), rtol=1e-9)
    np.testing.assert_allclose(figures['0']['max_abs_error'], 2.8, rtol=0.01)   # rate x 4 ms
    assert ab.build_parser().get_default('setpoint_hold_max') == SETPOINT_HOLD_MAX
    status, _, err = run_main(tmp_path / 'b', '--setpoint-hold-max', '-1')
    assert status == 2 and 'setpoint_hold_max must be >= 0' in err, err


@pytest.mark.parametrize('hold_max', [0.0, 0.02])
def test_setpoint_with_nan_rate_gives_no_reference(tmp_path, hold_max):
    """The controller refuses a setpoint with a non-finite field: its samples are not counted.

    Skipped and counted as non-finite; at hold_max 0 the rate is not used (the former figures).
    """
    write_ramp_bag(tmp_path / 'b', nan_rate_at=50)
    res = ab.analyze_bag(tmp_path / 'b', ab.AnalysisOptions(setpoint_hold_max=hold_max))
    t, r, y = _ramp_reference(hold_max)
    keep = np.ones(t.size, bool)
    if hold_max:
        keep[250:255] = False    # held from setpoint 50
    assert res.skipped_non_finite == 1000 - keep.sum()
    assert res.metrics.samples == keep.sum()
    core = tracking_metrics(t[keep], r[keep], y[keep])
    for key in ('mean_abs_error', 'rms_error', 'max_abs_error'):
        np.testing.assert_allclose(getattr(res.metrics, key), getattr(core, key), rtol=1e-9,
                                   atol=1e-9, err_msg=key)


def test_ramp_hold_carries_across_chunks(tmp_path, monkeypatch):
    """Chunked streaming: the setpoint carried into the next chunk keeps its own stamp (its age)."""
    write_ramp_bag(tmp_path / 'b')
    whole = ab.analyze_bag(tmp_path / 'b', ab.AnalysisOptions(setpoint_hold_max=0.002)).metrics
    monkeypatch.setattr(ab, 'CHUNK', 37)
    chunked = ab.analyze_bag(tmp_path / 'b', ab.AnalysisOptions(setpoint_hold_max=0.002)).metrics
    np.testing.assert_allclose(np.array(list(chunked.to_dict().values()), float),
                               np.array(list(whole.to_dict().values()), float), rtol=1e-12)
    np.testing.assert_allclose(chunked.max_abs_error, _largest_lag(0.002), rtol=1e-9)
