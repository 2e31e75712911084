"""The virtual I/O module with its plant in a child process (ROS-free), whatever its parent does.

Must hold: the child's module answers Modbus requests, steps its plant (the chamber pressure rises
under an open valve) and applies run-time settings (an exception fault, then none); bad settings
and a port in use are refused with a reason; while its parent is frozen (SIGSTOP: what a process
stalled inside a Fast DDS ``publish()`` looks like from outside) the module goes on answering and
its fieldbus watchdog zeroes the output on time; when its parent is SIGKILLed it closes its
listener. ``output_since`` is the module's own record of when the output took its voltage.
"""
from __future__ import annotations

import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from flap_force_sim import daq
from flap_force_sim import modbus_io as mb
from flap_force_sim.virtual_cell import CellProcess, VirtualCell

PROFILE = 'wago_750_352'      # a module with a fieldbus watchdog


def _kwargs(port=0, **settings):
    return dict(profile_spec=PROFILE, host='127.0.0.1', port=port, sample_rate=5000.0,
                sensor_noise=0.1, seed=0, step_period=0.002, max_catchup=0.05,
                settings=settings or None)


def _wait(predicate, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


def test_the_child_serves_steps_its_plant_and_takes_settings():
    prof = daq.load_profile(PROFILE)
    cell = CellProcess(**_kwargs())
    cell.start()
    link = mb.ModbusLink(prof, '127.0.0.1', cell.port, 0.5)
    try:
        assert cell.port > 0 and cell.pid is not None
        link.connect()
        p0 = prof.decode(link.exchange(prof.output_block(8.0))).values['pressure']
        t_write = time.time()
        for _ in range(100):                      # 0.2 s of an open valve
            d = prof.decode(link.exchange(prof.output_block(8.0)))
            time.sleep(0.002)
        assert d.values['pressure'] > p0 + 5e4, (p0, d.values)
        assert _wait(lambda: abs(cell.status['output_voltage'] - 8.0) < 0.01, 2.0), cell.status
        assert abs(cell.status['output_since'] - t_write) < 0.1, (cell.status, t_write)
        assert cell.status['requests'] >= 101 and cell.status['steps'] > 0

        cell.apply({'fault': 'exception', 'exception_code': 4})
        time.sleep(0.05)
        with pytest.raises(mb.LinkFault) as exc:
            link.exchange(prof.output_block(1.0))
        assert exc.value.name == 'exception_response'
        cell.apply({'fault': 'none'})
        assert _wait(lambda: cell.status.get('fault') == 'none', 2.0)
        prof.decode(link.exchange(prof.output_block(1.0)))

        with pytest.raises(ValueError, match='fault .*one of'):
            cell.apply({'fault': 'melt'})
        with pytest.raises(ValueError, match='latency'):
            cell.apply({'latency': float('nan')})
        assert not cell.errors
    finally:
        link.close()
        cell.stop()
    assert cell.stopped.is_set() and not cell.status['listening']


def test_a_port_in_use_is_refused_with_its_reason():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        s.listen()
        port = s.getsockname()[1]
        cell = CellProcess(**_kwargs(port=port))
        with pytest.raises(ValueError, match=f'cannot listen on 127.0.0.1:{port}'):
            cell.start()
        with pytest.raises(ValueError, match=f'cannot listen on 127.0.0.1:{port}'):
            VirtualCell(**_kwargs(port=port)).start()


def test_bad_settings_are_refused_before_a_child_starts():
    with pytest.raises(ValueError, match='fault_channel'):
        CellProcess(**_kwargs(fault_channel='torque'))
    with pytest.raises(ValueError, match='unknown setting'):
        VirtualCell(**_kwargs(colour='red'))


def test_the_module_runs_on_while_its_parent_is_frozen_and_closes_when_it_dies(tmp_path):
    prof = daq.load_profile(PROFILE)
    script = tmp_path / 'parent.py'
    script.write_text(textwrap.dedent(f"""
        import time
        from flap_force_sim.virtual_cell import CellProcess
        if __name__ == '__main__':
            cell = CellProcess(**{_kwargs()!r})
            cell.start()
            print(cell.port, flush=True)
            while True:
                time.sleep(0.01)
    """))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    link = None
    try:
        port = int(parent.stdout.readline())
        link = mb.ModbusLink(prof, '127.0.0.1', port, 0.5)
        link.connect()                         # the bridge's set-up starts the module watchdog
        prof.decode(link.exchange(prof.output_block(6.5)))
        parent.send_signal(signal.SIGSTOP)     # the ROS side held up: the module is not
        try:
            for _ in range(50):
                d = prof.decode(link.exchange(prof.output_block(6.5)))
                time.sleep(0.004)
            p_open = d.values['pressure']
            # silence from the master: the module's own watchdog zeroes the output (the valve
            # exhausts), and the physics behind it runs on: the next answer shows the fall
            time.sleep(prof.watchdog.timeout * 2.5)
            d = prof.decode(link.exchange(prof.output_block(6.5)))
            p_after = d.values['pressure']
            print(f'parent stopped: chamber {p_open / 1e5:.2f} bar with 6.5 V, '
                  f'{p_after / 1e5:.2f} bar after {2.5 * prof.watchdog.timeout:.2f} s of silence')
            assert p_after < p_open - 1e5, (p_open, p_after)
        finally:
            parent.send_signal(signal.SIGCONT)
        parent.send_signal(signal.SIGKILL)
        parent.wait(5)
        link.close()

        def closed():
            try:
                link.connect()
            except mb.LinkFault:
                return True
            link.close()
            return False
        assert _wait(closed, 5.0), 'the module still listens after its parent died'
    finally:
        if link is not None:
            link.close()
        if parent.poll() is None:
            parent.kill()
            parent.wait(5)


def test_the_watchdog_expiry_is_stamped_by_the_module():
    prof = daq.load_profile(PROFILE)
    cell = VirtualCell(**_kwargs())
    cell.start()
    link = mb.ModbusLink(prof, '127.0.0.1', cell.port, 0.5)
    try:
        link.connect()
        t_last = time.time()       # the request's arrival comes after this
        prof.decode(link.exchange(prof.output_block(6.5)))
        assert cell.snapshot()['output_voltage'] == pytest.approx(6.5, abs=0.01)
        end = time.monotonic() + prof.watchdog.timeout * 3
        while time.monotonic() < end:
            cell.tick()
            time.sleep(0.002)
        snap = cell.snapshot()
        assert snap['watchdog_expired'] and snap['output_voltage'] == 0.0
        delay = snap['output_since'] - t_last
        assert prof.watchdog.timeout <= delay < prof.watchdog.timeout + 0.05, delay
    finally:
        link.close()
        cell.close()


SAMPLE_PATH = (Path(__file__).resolve().parents[1]
               / 'src/flap_force_control/paths/blade_section.csv')


@pytest.mark.parametrize('mode', ['hertz', 'point'])
def test_the_contact_takes_the_paths_curvature_at_the_arc_length(mode):
    """As plant_sim with path_file: the radius felt at s, over the Hertz patch or at the point."""
    from flap_force_common.path import PolishPath
    from flap_force_sim.contact_patch import ContactPatch, patch_radius

    cell = VirtualCell(**_kwargs(), path_file=str(SAMPLE_PATH), contact_patch=mode)
    patch = ContactPatch.from_path(PolishPath.from_csv(SAMPLE_PATH))
    model = cell.plant.contact_models[0]
    r0 = float(cell.plant.curvature_radius[0])
    cell.plant.step(6.0, 0.3)                      # pressed on: an interference, a patch
    d = float(cell.plant.deformation[0])
    assert d > 0.0
    s = 0.5 * patch.length
    cell.set_arc_length(s)
    want = (patch_radius(patch, s, model, d)[0] if mode == 'hertz'
            else model.clip_radius(patch.radius(s, 0.0)))
    np.testing.assert_allclose(cell.plant.curvature_radius[0], want, rtol=1e-12)
    snap = cell.snapshot()
    assert snap['arc_length_mm'] == pytest.approx(s * 1e3)
    assert (snap['patch_half_width_mm'] > 0.0) == (mode == 'hertz')
    assert want != r0


def test_without_a_path_the_curvature_stays_and_a_bad_path_names_its_line(tmp_path):
    cell = VirtualCell(**_kwargs())
    r0 = float(cell.plant.curvature_radius[0])
    cell.set_arc_length(0.01)
    assert float(cell.plant.curvature_radius[0]) == r0
    bad = tmp_path / 'bad.csv'
    lines = SAMPLE_PATH.read_text().splitlines()
    lines[10] = '28.75,-1.10,forty,0.30,-0.95,0.0,150.0'
    bad.write_text('\n'.join(lines) + '\n')
    with pytest.raises(ValueError, match='bad.csv:11'):
        VirtualCell(**_kwargs(), path_file=str(bad))
    with pytest.raises(ValueError, match='contact_patch'):
        VirtualCell(**_kwargs(), path_file=str(SAMPLE_PATH), contact_patch='disc')


def test_the_child_follows_the_arc_length_it_is_handed():
    cell = CellProcess(**_kwargs(), path_file=str(SAMPLE_PATH))
    cell.start()
    try:
        r0 = cell.status['curvature_radius_mm']
        cell.set_arc_length(0.004)
        assert _wait(lambda: cell.status.get('arc_length_mm') == pytest.approx(4.0), 2.0), \
            cell.status
        assert cell.status['curvature_radius_mm'] != r0
    finally:
        cell.stop()
