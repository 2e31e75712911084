"""ROS-free tests of the DAQ core: profiles, scaling round trips, refused registers, Modbus."""
from __future__ import annotations

import math
import time

import pytest

from flap_force_sim import daq
from flap_force_sim import modbus_io as mb

VALUES = {'force': [0.0, 0.5, 37.25, 115.0, 170.0],
          'pressure': [101325.0, 2.5e5, 6.9e5],
          'position': [0.0, 0.0123, 0.049]}


@pytest.mark.parametrize('name', daq.shipped_profiles())
def test_scaling_round_trip_every_shipped_profile(name):
    prof = daq.load_profile(name)
    assert prof.sources and prof.name == name
    for c in prof.channels:
        tol = abs(c.resolution * c.sensitivity)   # one count in engineering units
        for v in VALUES[c.quantity]:
            got, fault, _ = c.decode(c.encode(v))
            assert not fault, (name, c.quantity, v, fault)
            assert abs(got - v) <= tol, (name, c.quantity, v, got, tol)
    out = prof.output
    for u in (0.0, 2.5, 5.0, 7.77, 10.0):
        assert abs(out.decode(out.encode(u)) - u) <= out.resolution
    assert out.decode(out.encode(math.nan)) == out.safe_voltage
    assert out.encode(12.0) == out.encode(10.0) and out.encode(-3.0) == out.encode(0.0)


def test_shipped_profiles_and_transactions():
    names = daq.shipped_profiles()
    assert {'wago_750_352', 'adam_6024'} <= set(names)
    wago, adam = daq.load_profile('wago_750_352'), daq.load_profile('adam_6024')
    assert wago.transactions_per_period() == 1 and wago.watchdog.kind == 'wago_alternative'
    assert adam.transactions_per_period() == 2 and adam.watchdog.kind == 'none'
    assert adam.without_watchdog and wago.has_position and not adam.has_position


def test_signed_channel_round_trip():
    c = daq.AnalogChannel(quantity='force', signed=True, signal_min=-10.0, signal_max=10.0,
                          raw_min=-0x7FFF, raw_max=0x7FFF, valid_min=-10.0, valid_max=10.0,
                          sensitivity=10.0)
    for v in (-99.0, -1.0, 0.0, 55.5):
        raw = c.encode(v)
        assert 0 <= raw <= 0xFFFF
        assert abs(c.decode(raw)[0] - v) < 0.01
    assert c.encode(-50.0) & 0x8000   # two's complement on the wire


def test_garbage_and_out_of_range_registers_are_refused():
    wago = daq.load_profile('wago_750_352')
    f, p = wago.channel('force'), wago.channel('pressure')
    assert f.decode(0xFFFF)[1] == 'input_status'        # status bits set
    assert f.decode(0x8000)[1] == 'raw_out_of_range'     # beyond 0x7FF8
    assert f.decode(0x0000)[1] == 'signal_out_of_range'  # 0 V: broken wire below the live zero
    assert p.decode(p.encode(0.0, wire_break=True))[1] == 'input_status'   # 0x0003
    assert p.decode(0x0003)[1] == 'input_status'
    assert f.decode(-1)[1] == 'bad_response' and f.decode(70000)[1] == 'bad_response'
    adam = daq.load_profile('adam_6024')
    pa = adam.channel('pressure')
    value, fault, detail = pa.decode(pa.encode(0.0, wire_break=True))
    assert math.isnan(value) and fault == 'signal_out_of_range' and 'wire break' in detail
    d = wago.decode([0] * 3)
    assert not d.values and d.faults['force'][0] == 'bad_response'
    good = [wago.channel(q).encode(v) if wago.channel(q) else 0
            for q, v in (('force', 10.0), ('position', 0.01), ('x', 0), ('y', 0),
                         ('pressure', 2e5), ('z', 0))]
    d = wago.decode(good)
    assert set(d.values) == {'force', 'position', 'pressure'} and not d.faults
    good[0] = 0x7FFF
    d = wago.decode(good)
    assert 'force' not in d.values and d.faults['force'][0] == 'input_status'


def test_malformed_profile_names_file_key_and_line(tmp_path):
    src = daq.profile_path('wago_750_352').read_text()
    bad = tmp_path / 'bad.yaml'
    bad.write_text(src.replace('      sensitivity: 20.0', '      sensitivity: 0.0'))
    with pytest.raises(ValueError) as exc:
        daq.load_profile(str(bad))
    msg = str(exc.value)
    line = next(i for i, t in enumerate(bad.read_text().splitlines(), 1)
                if 'sensitivity: 0.0' in t)
    assert str(bad) in msg and 'channels.force.sensitivity' in msg and f'line {line}' in msg
    bad.write_text(src.replace('  transaction: fc23', '  transaction: fc99'))
    with pytest.raises(ValueError, match=r'bad.yaml: profile.transaction \(line \d+\)'):
        daq.load_profile(str(bad))
    bad.write_text(src.replace('    word: 0\n    readback', '    wrd: 0\n    readback'))
    with pytest.raises(ValueError, match=r'output.wrd \(line \d+\).*unknown key'):
        daq.load_profile(str(bad))
    bad.write_text(src.replace('      word: 4', '      word: 9'))
    with pytest.raises(ValueError, match='channels.pressure.word'):
        daq.load_profile(str(bad))
    bad.write_text('profile: [1, 2')
    with pytest.raises(ValueError, match='not valid YAML'):
        daq.load_profile(str(bad))
    with pytest.raises(ValueError, match='shipped profiles'):
        daq.load_profile('no_such_module')


def test_backoff_is_exponential_and_bounded():
    b = mb.Backoff(0.05, 0.3)
    assert [b.next() for _ in range(5)] == [0.05, 0.1, 0.2, 0.3, 0.3]
    b.reset()
    assert b.next() == 0.05


@pytest.mark.parametrize('name', ['wago_750_352', 'adam_6024'])
def test_link_against_virtual_module(name):
    prof = daq.load_profile(name)
    mod = mb.VirtualModule(prof, lambda u: {'force': 42.0, 'pressure': 3e5, 'position': 0.02})
    srv = mb.VirtualServer(mod, port=0, latency=0.0, jitter=0.0)
    srv.start()
    link = mb.ModbusLink(prof, '127.0.0.1', srv.port, 0.5)
    try:
        link.connect()
        d = prof.decode(link.exchange(prof.output_block(6.5)))
        assert abs(d.values['force'] - 42.0) < 0.1 and not d.faults
        assert abs(mod.output_volts - 6.5) < 0.01
        assert mod.wd_running == (prof.watchdog.kind != 'none')
        mod.exception_code = 4
        with pytest.raises(mb.LinkFault) as exc:
            link.exchange(prof.output_block(1.0))
        assert exc.value.name == 'exception_response' and exc.value.link_up
        mod.exception_code = 0
        mod.wire_break = 'pressure'
        d = prof.decode(link.exchange(prof.output_block(1.0)))
        assert 'pressure' in d.faults and 'force' in d.values
        mod.wire_break = ''
        if prof.watchdog.kind != 'none':     # silence: the module's watchdog zeroes the output
            time.sleep(prof.watchdog.timeout * 2.5)
            mod.check_watchdog()
            assert mod.wd_expired and mod.output_volts == 0.0
        srv.set_link(False)
        with pytest.raises(mb.LinkFault) as exc:
            link.exchange(prof.output_block(1.0))
        assert exc.value.name in ('link_down', 'timeout')
        link.close()
        with pytest.raises(mb.LinkFault):
            link.connect()
        srv.set_link(True)
        link.connect()
        d = prof.decode(link.exchange(prof.output_block(3.0)))
        assert 'force' in d.values and abs(mod.output_volts - 3.0) < 0.01
    finally:
        link.close()
        srv.stop()


@pytest.mark.parametrize('name', ['wago_750_352', 'adam_6024'])
def test_a_written_output_acts_from_its_write_on(name):
    """The physics up to a write holds the old output; the new one acts from the write.

    FC 23 writes before it reads: without the refresh at the write, the read's refresh
    integrated the new voltage back over the time since the last refresh (one exchange, up to
    2.5 ms through the bridge), so the valve acted before it was told to. A commissioning replay
    of a bag recorded through the bridge and virtual_io, with the true plant: 0.785 N before,
    0.563 N after.
    """
    prof = daq.load_profile(name)
    held = []
    mod = mb.VirtualModule(prof, lambda u: held.append(round(u, 3)) or {
        'force': 40.0, 'pressure': 3e5, 'position': 0.02})
    o = prof.output
    start = prof.output_block(2.0)
    fc = 23 if prof.transaction == 'fc23' else 16
    assert mod.set(fc, prof.output_address, start) == 0
    held.clear()
    assert mod.set(fc, prof.output_address, prof.output_block(7.0)) == 0
    assert held == [round(o.decode(o.encode(2.0)), 3)]      # up to the write: the old output
    mod.get(fc if fc == 23 else prof.read_function, prof.input_address, prof.input_count)
    assert held[-1] == round(o.decode(o.encode(7.0)), 3)     # from it on: the new one
    held.clear()
    assert mod.set(fc, prof.output_address, prof.output_block(7.0)) == 0
    assert held == []                                        # an unchanged output: no refresh


def test_fc23_refused_by_a_module_without_it():
    adam = daq.load_profile('adam_6024')
    mod = mb.VirtualModule(adam, lambda u: {'force': 1.0, 'pressure': 2e5})
    assert mod.set(23, 10, [0]) == 1       # illegal function
    assert mod.get(3, 50, 1) == 2          # illegal data address


@pytest.mark.parametrize('name', ['wago_750_352', 'adam_6024'])
def test_one_late_answer_is_swallowed_without_a_reconnect(name):
    """A single answer later than the timeout costs one period, not the connection.

    The module answers one request 220 ms late (timeout 150 ms): the loop reports ``timeout``,
    swallows the late answer (``resyncs``), writes the safe output on the same connection and
    goes on pairing each request with its own answer: no reconnect, the watchdog set once.
    """
    prof = daq.load_profile(name)
    force = iter(range(10**9))
    mod = mb.VirtualModule(prof, lambda u: {'force': 40.0 + (next(force) % 7) * 0.1,
                                            'pressure': 3e5, 'position': 0.02})
    srv = mb.VirtualServer(mod, port=0, latency=0.0, jitter=0.0)
    late = []
    plain = srv.response_delay
    srv.response_delay = lambda: late.pop() if late else plain()
    srv.start()
    link = mb.ModbusLink(prof, '127.0.0.1', srv.port, 0.15)
    faults, samples = [], []
    loop = mb.BridgeLoop(prof, link, 200.0, lambda: 6.0, lambda st, d: samples.append(d),
                         lambda n, d: faults.append(n), stale_after=0.0)
    loop.start()
    try:
        deadline = time.monotonic() + 5.0
        while len(samples) < 20 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(samples) >= 20, 'the loop does not run'
        late.append(0.22)
        time.sleep(0.6)
        n = len(samples)
        time.sleep(0.2)
        assert len(samples) > n + 10, 'the loop did not resume'
    finally:
        loop.stop()
        srv.stop()
    st = loop.stats
    assert 'timeout' in faults and faults[-1] == '', faults
    # >= 1: a loaded machine may add a late answer of its own (2 seen at a load of 11)
    assert st['resyncs'] >= 1 and st['reconnects'] == 0 and st['connects'] == 1, st
    forces = [d.values['force'] for d in samples[-10:]]
    assert all(39.9 < f < 40.7 for f in forces), forces
