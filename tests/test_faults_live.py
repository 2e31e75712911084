"""Faults injected into the running closed loop over DDS, one at a time, each with recovery.

plant_sim and controller run as installed executables on a private domain; this test's node
publishes a step setpoint (reliable, transient local) and records valve_command, force,
controller_state and /diagnostics. Plant faults use plant_sim's live parameters
(``supply_pressure``, ``fault_valve_stuck``, ``fault_leak_factor``, ``fault_sensor_offset_rate``,
``initial_gap`` + ``~/reset`` for a lift-off); node faults are SIGKILL and a restart.

What is asserted (must hold): no node crashes (no Traceback, still running unless killed), the fault
is named on /diagnostics, the safe state comes within one watchdog period plus 0.3 s of scheduling
margin where the fault calls for it, and the loop re-engages on its own after each fault. What is
measured and printed: error during each fault, time to the safe state, time to re-engage.

Now and then the surviving process is held up right after its peer is SIGKILLed (plant_sim for
1-3 s after the controller, the controller for about 1.0 s after plant_sim). The cause is in Fast
DDS 2.14's shared-memory transport, not in these nodes: py-spy dumps of the held-up survivor show
its executor thread inside ``publish()``, in ``boost::interprocess::interprocess_mutex::lock`` under
``SharedMemManager::Port::try_push``: a shared-memory port mutex was left locked by the killed
peer, and Fast DDS builds boost with a 1000 ms lock timeout, so each push into that port waits 1 s
before it gives up (1.0, 2.0, 3.0 s). RELIABILITY.md, "The SIGKILL stall", and
benchmarks/kill_stall.py. What must hold then, and is asserted: plant_sim's ticks and plant pause
together, so the simulated valve holds the dead controller's last command for no more than
``command_timeout`` of plant time (``held_plant_time``; the report is late by the wall clock, with
an overrun counted); the held-up controller publishes nothing, so no engaged command goes out
without a force sample. The wall-clock delays are printed.
"""
from __future__ import annotations

import signal
import time

import numpy as np
import pytest
import ros_helpers

pytestmark = pytest.mark.ros

SETPOINT = 60.0
#: Faults a scheduling stall on 2 shared cores may raise without any injected fault (the closed-loop
#: test sees the same); any other fault during a plant fault is an invented one. plant_sim stamps a
#: sample with the instant its tick advanced the plant to, so a stall between that and the publish
#: makes the sample arrive old (``stale_stamp``, seen once in a fresh clone during "supply
#: halved"); a stall before the tick leaves a gap (``stale_force``). Same cause, two names.
STALL_FAULTS = {'', 'stale_force', 'stale_stamp'}


class Loop:
    """plant_sim + controller processes and the recording test node."""

    def __init__(self, domain_id, ctx):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rcl_interfaces.srv import SetParameters
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from std_srvs.srv import Trigger

        from flap_force_common import ros as rc
        from flap_force_msgs.msg import ControllerState, ForceSetpoint, ValveCommand

        self.rc = rc
        self.domain_id = domain_id
        self.procs = {}
        self.outs = {'plant_sim': [], 'controller': []}
        self.start('plant_sim')
        self.start('controller')
        self.node = Node('faults_live_test', context=ctx)
        self.state, self.cmd, self.force_t, self.diag = [], [], [], []
        n = self.node
        n.create_subscription(ControllerState, 'controller_state',
                              lambda m: self.state.append(
                                  (rc.stamp_to_sec(m.header.stamp), m.reference, m.measured,
                                   m.safe_state, m.command)), rc.SENSOR_QOS)
        n.create_subscription(ValveCommand, 'valve_command',
                              lambda m: self.cmd.append(
                                  (rc.stamp_to_sec(m.header.stamp), m.voltage, m.safe_state,
                                   m.fault)), rc.SENSOR_QOS)
        n.create_subscription(WrenchStamped, 'force',
                              lambda m: self.force_t.append(rc.stamp_to_sec(m.header.stamp)),
                              rc.SENSOR_QOS)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, rc.DIAGNOSTICS_QOS)
        self.sp_pub = n.create_publisher(ForceSetpoint, 'force_setpoint', rc.SETPOINT_QOS)
        self.set_client = n.create_client(SetParameters, '/plant_sim/set_parameters')
        self.reset_client = n.create_client(Trigger, '/plant_sim/reset')
        self._SetParameters, self._Trigger = SetParameters, Trigger
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(n)

    def start(self, name):
        pkg = 'flap_force_sim' if name == 'plant_sim' else 'flap_force_control'
        self.procs[name] = ros_helpers.start(pkg, name, self.domain_id)

    def kill(self, name):
        p = self.procs[name]
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
        self.outs[name].append(p.stdout.read() or '')

    def _on_diag(self, arr):
        t = self.rc.stamp_to_sec(arr.header.stamp)
        for s in arr.status:
            self.diag.append((t, s.name, s.level[0] if isinstance(s.level, bytes) else s.level,
                              s.message, {kv.key: kv.value for kv in s.values}))

    def spin(self, seconds, predicate=None):
        return ros_helpers.spin_until(self.ex, predicate or (lambda: False), seconds)

    def setpoint(self, force):
        self.sp_pub.publish(ros_helpers.flat_setpoint(self.node, force))

    def _call(self, client, request, timeout=10.0):
        assert client.wait_for_service(timeout_sec=timeout), client.srv_name
        fut = client.call_async(request)
        assert self.spin(timeout, fut.done), f'{client.srv_name}: no answer'
        return fut.result()

    def set_plant(self, **params):
        from rclpy.parameter import Parameter
        req = self._SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in params.items()]
        res = self._call(self.set_client, req)
        assert all(r.successful for r in res.results), [r.reason for r in res.results]

    def reset_plant(self):
        res = self._call(self.reset_client, self._Trigger.Request())
        assert res.success, res.message

    def tracking(self, ref=SETPOINT, since=0):
        return (len(self.state) > since and self.state[-1][1] == ref
                and not self.state[-1][3])

    def wait_tracking(self, timeout=20.0, ref=SETPOINT):
        """Wait for a controller_state received from now on at ``ref``, not in the safe state."""
        t0, n0 = time.monotonic(), len(self.state)
        ok = self.spin(timeout, lambda: self.tracking(ref, n0))
        return ok, time.monotonic() - t0

    def window(self, seconds):
        """Spin ``seconds``; return the controller_state samples received meanwhile."""
        n0, d0 = len(self.state), len(self.diag)
        self.spin(seconds)
        return self.state[n0:], self.diag[d0:]

    def alive(self):
        return {k: p.poll() is None for k, p in self.procs.items()}

    def close(self):
        for name in ('controller', 'plant_sim'):
            p = self.procs[name]
            if p.poll() is None:
                self.outs[name].append(ros_helpers.stop(p))
        self.ex.shutdown()
        self.node.destroy_node()


def controller_faults(diags):
    return {d[4].get('fault', '') for d in diags if d[1].endswith('force loop')}


def errors(states):
    """Mean and max |e| [N] over the engaged samples of ``states`` (nan when there is none).

    A sample in the safe state has no reference (nan): a scheduling-stall trip inside a window
    (``STALL_FAULTS``, checked where it matters) leaves such samples, which say nothing of the
    tracking.
    """
    e = np.array([s[2] - s[1] for s in states if not s[3]])
    if e.size == 0:
        return np.nan, np.nan
    return float(np.mean(np.abs(e))), float(np.max(np.abs(e)))


@pytest.fixture
def loop(domain_id, ros_context):
    lp = Loop(domain_id, ros_context)
    lp.setpoint(SETPOINT)
    ok, t = lp.wait_tracking(30.0)
    assert ok, (lp.state[-1] if lp.state else 'no controller_state', lp.alive())
    lp.spin(1.0)  # settle
    yield lp
    lp.close()
    for name, outs in lp.outs.items():
        for out in outs:
            assert 'Traceback' not in out, f'{name}:\n{out}'


def _recover(lp, label, report, bound=6.0):
    """Back to normal: the loop re-engages and tracks the step with mean |e| below ``bound``."""
    ok, t = lp.wait_tracking(15.0)
    assert ok, f'{label}: loop did not re-engage'
    for _ in range(3):  # a window free of scheduling-stall trips, up to 3 tries
        states, _ = lp.window(1.0)
        if states and not any(s[3] for s in states):
            break
    mae, _ = errors(states)
    report.append(f'{label:<24} recovery: re-engaged after {t:.2f} s, mean |e| {mae:.2f} N')
    assert mae < bound, f'{label}: after recovery mean |e| {mae:.2f} N'


def test_plant_faults_one_at_a_time(loop):
    from flap_force_sim.params import PlantParams

    lp, rep = loop, []
    base, _ = lp.window(1.0)
    mae0, _ = errors(base)
    rep.append(f'{"baseline":<24} mean |e| {mae0:.2f} N over {len(base)} samples')

    # supply pressure halved (absolute): tracks or saturates, no invented fault
    p_supply = PlantParams().p_supply
    lp.set_plant(supply_pressure=0.5 * p_supply)
    states, diags = lp.window(2.0)
    mae, emax = errors(states)
    sat = np.mean([s[4] >= 9.999 for s in states]) if states else np.nan
    faults = controller_faults(diags) | {c[3] for c in lp.cmd[-len(states):]}
    rep.append(f'{"supply halved":<24} ({p_supply / 1e6:.2f} -> {p_supply / 2e6:.2f} MPa abs) '
               f'mean |e| {mae:.2f} N, max {emax:.1f} N, command '
               f'saturated {100 * sat:.0f} %, faults {sorted(faults - {""})}')
    assert faults <= STALL_FAULTS, f'supply halved: invented fault {faults}'
    assert all(lp.alive().values())
    lp.set_plant(supply_pressure=p_supply)
    _recover(lp, 'supply halved', rep)

    # valve stuck: the spool freezes; a setpoint step the controller cannot follow
    lp.set_plant(fault_valve_stuck=True)
    lp.setpoint(40.0)
    states, diags = lp.window(2.0)
    mae, emax = errors(states)
    u = np.array([s[4] for s in states]) if states else np.array([np.nan])
    named = [d for d in diags if d[1].endswith(': valve') and 'valve stuck' in d[3]]
    rep.append(f'{"valve stuck (60->40 N)":<24} mean |e| {mae:.2f} N, max {emax:.1f} N; controller '
               f'command {u.min():.2f}..{u.max():.2f} V (last {u[-1]:.2f} V), faults '
               f'{sorted(controller_faults(diags) - {""})}')
    assert named, 'plant_sim /diagnostics did not name the stuck valve'
    assert mae > 5.0, ('a stuck valve should leave the 20 N step untracked', len(states),
                       sum(s[3] for s in states), lp.alive())
    assert all(lp.alive().values())
    lp.set_plant(fault_valve_stuck=False)
    lp.setpoint(SETPOINT)
    _recover(lp, 'valve stuck', rep)

    # leakage x5: degrades, holds
    lp.set_plant(fault_leak_factor=5.0)
    states, diags = lp.window(2.0)
    mae, emax = errors(states)
    rep.append(f'{"leakage x5":<24} mean |e| {mae:.2f} N, max {emax:.1f} N, faults '
               f'{sorted(controller_faults(diags) - {""})}')
    assert controller_faults(diags) <= STALL_FAULTS
    assert mae < 6.0, f'leakage x5: tracking lost, mean |e| {mae:.2f} N'
    lp.set_plant(fault_leak_factor=1.0)
    _recover(lp, 'leakage x5', rep)

    # sensor offset drift: the loop tracks the biased reading, the true force moves away
    rate = 5.0
    lp.set_plant(fault_sensor_offset_rate=rate)
    states, diags = lp.window(2.0)
    lp.spin(1.2)  # one more plant_sim diagnostics report with the contact force
    mae, emax = errors(states)
    contact = [float(d[4]['contact_force']) for d in lp.diag if d[1].endswith(': contact')]
    named = [d for d in lp.diag if d[1].endswith(': valve') and 'sensor offset drift' in d[3]]
    rep.append(f'{"sensor drift 5 N/s":<24} mean |e| of the reading {mae:.2f} N over 2 s; true '
               f'contact force in the last plant_sim report {contact[-1]:.1f} N (reading '
               f'{SETPOINT:.0f} N; offset {rate:g} N/s x up to 3.2 s)')
    assert named, 'plant_sim /diagnostics did not name the drift'
    assert controller_faults(diags) <= STALL_FAULTS
    lp.set_plant(fault_sensor_offset_rate=0.0)
    _recover(lp, 'sensor drift', rep)

    print('\n' + '\n'.join(rep))


def test_liftoff_and_touchdown(loop):
    lp, rep = loop, []
    # lift-off (reset with a 1 mm gap: slide retracted, chamber exhausted) and touch-down
    lp.set_plant(initial_gap=0.001)
    n0, d0 = len(lp.state), len(lp.diag)
    lp.reset_plant()
    lp.spin(3.0)
    states, diags = lp.state[n0:], lp.diag[d0:]
    refs = np.array([s[1] for s in states])
    meas = np.array([s[2] for s in states])
    faults = controller_faults(diags) | {c[3] for c in lp.cmd[-len(states):]}
    approach = bool(np.any(refs < SETPOINT - 1.0))
    low = np.flatnonzero(meas < 2.0)
    touch = (float(states[int(np.flatnonzero(meas[low[0]:] >= 2.0)[0]) + low[0]][0]
                   - states[low[0]][0]) if low.size and np.any(meas[low[0]:] >= 2.0) else np.nan)
    rep.append(f'{"lift-off 1 mm, touch-down":<24} contact lost then regained after {touch:.3f} s, '
               f'peak force {meas.max():.1f} N (limit 200 N), '
               f'soft-touch approach seen: {approach}, faults {sorted(faults - {""})}')
    assert all(lp.alive().values())
    lp.set_plant(initial_gap=0.0)
    _recover(lp, 'lift-off', rep)
    print('\n' + '\n'.join(rep))
    # A lift-off is no fault, but the controller sequences it like one: the force below
    # contact_threshold for contact_loss_time sends it back to approach, and the touch-down ramps
    # from the contact force (before that it stayed in track, opened the valve on the 60 N error
    # and touched down with 192-196 N of the 200 N force_limit).
    assert approach, 'no soft-touch approach after the lift-off'
    assert 'force_limit' not in faults, faults
    assert meas.max() < SETPOINT + 30.0, f'touch-down peak {meas.max():.1f} N'  # 61.5 N seen
    losses = [int(float(d[4].get('contact_losses', 0))) for d in diags
              if d[1].endswith(': force loop')]
    assert losses and max(losses) >= 1, 'contact_losses not counted on /diagnostics'


def test_node_kills_and_restarts(loop):
    lp, rep = loop, []
    # controller killed: plant_sim's command watchdog puts the valve safe within command_timeout
    command_timeout = 0.1
    lp.spin(0.5)
    d0 = len(lp.diag)
    lp.kill('controller')
    last_cmd = max(c[0] for c in lp.cmd)

    def timed_out():
        return any(d[1].endswith(': valve') and d[4].get('state') == 'timeout'
                   for d in lp.diag[d0:])

    assert lp.spin(5.0, timed_out), 'plant_sim did not report the command timeout'
    d = next(d for d in lp.diag[d0:] if d[1].endswith(': valve') and d[4]['state'] == 'timeout')
    delay = d[0] - last_cmd
    timing = [x for x in lp.diag[d0:] if x[1].endswith(': timing')]
    rep.append(f'controller SIGKILL: valve safe (plant_sim "{d[3][:40]}...") {1000 * delay:.0f} '
               f'ms after the last valve_command (command_timeout {1000 * command_timeout:.0f} ms; '
               f'command_age {d[4]["command_age"]} s when reported, plant_sim overruns '
               f'{timing[-1][4]["overruns"] if timing else "?"})')
    print(rep[-1])
    assert d[2] == 2 and 'command timeout' in d[3]
    # What the simulated valve held, on the simulation's own clock: the plant time the last
    # command acted for. Now and then plant_sim's process is held up for 1-3 s right after the
    # controller is SIGKILLed (its tick blocked in publish(): Fast DDS's shared-memory transport
    # waits 1000 ms per push on a port mutex the controller held; py-spy dumps,
    # benchmarks/kill_stall.py). Its ticks and its plant stop together, so the watchdog reports
    # late by the wall clock but the simulated valve held the command no longer; the tick that ends
    # the pause judges the command by its stamp (plant_sim_core.stale_after_pause).
    # The bound: command_timeout plus the tick interval the last command arrived in (the plant
    # integrates that whole interval with it, a zero-order hold on the ticks; at most max_catchup,
    # 0.05 s). Measured 100.0-102.8 ms, and 1.0 ms when the process was held up at the kill.
    held = float(d[4]['held_plant_time'])
    assert 0.0 <= held <= command_timeout + 0.05, d
    rep[-1] += f'; the last command acted for {1000 * held:.1f} ms of plant time'
    if delay >= command_timeout + 0.3:
        # A late report: plant_sim held up (an overrun: Fast DDS SHM transport, publish() blocked
        # on a port mutex the killed peer held), or its trip report not seen by this test's node
        # while plant_sim ran on (seen in kill_stall: the next periodic report was the first one
        # received, 1.7 s after the kill, held_plant_time 100 ms). Either way the valve's figure
        # is held_plant_time, asserted above.
        overruns = int(timing[-1][4]['overruns']) if timing else 0
        rep.append(f'late report after the controller SIGKILL: {1000 * delay:.0f} ms after the '
                   f'last command by the wall clock, plant_sim overruns {overruns} (the '
                   f'simulated valve held the command {1000 * held:.1f} ms of plant time)')
    assert lp.procs['plant_sim'].poll() is None
    lp.start('controller')
    ok, t = lp.wait_tracking(30.0)
    assert ok, 'controller restart: loop did not re-engage'
    rep.append(f'controller restart: tracking {SETPOINT:.0f} N again {t:.2f} s after the start '
               f'(setpoint from transient local)')
    lp.spin(1.5)
    valve = [d for d in lp.diag if d[1].endswith(': valve')]
    assert valve[-1][4].get('state') == 'active', valve[-1]

    # plant_sim killed: the controller goes safe within watchdog_timeout with stale_force
    watchdog = 0.05
    d0 = len(lp.diag)
    lp.kill('plant_sim')
    gone = time.time()   # plant_sim has exited: no force sample is stamped after this
    lp.spin(0.2)
    last_force = max(lp.force_t)   # the last one this test received
    assert lp.spin(5.0, lambda: lp.cmd[-1][2] and lp.cmd[-1][3] == 'stale_force')
    first_safe = next(c[0] for c in lp.cmd if c[0] > last_force and c[2])
    delay = first_safe - last_force

    def said_stale():
        return any(d[1].endswith('force loop') and d[4].get('fault') == 'stale_force'
                   and d[2] == 2 for d in lp.diag[d0:])

    assert lp.spin(3.0, said_stale), 'controller /diagnostics did not say stale_force'
    diag_t = next(d[0] for d in lp.diag[d0:] if d[1].endswith('force loop')
                  and d[4].get('fault') == 'stale_force')
    rep.append(f'plant_sim SIGKILL: safe state (stale_force) {1000 * delay:.0f} ms after the last '
               f'force sample (watchdog {1000 * watchdog:.0f} ms); /diagnostics ERROR after '
               f'{1000 * (diag_t - last_force):.0f} ms')
    if delay >= watchdog + 0.3:
        # The mirror of the finding above: the controller's process published nothing at all
        # for about 1.0 s right after plant_sim was SIGKILLed (seen 1.003-1.015 s). The same
        # cause: its publish() waits 1000 ms on a shared-memory port mutex plant_sim held.
        # (FASTDDS_BUILTIN_TRANSPORTS=UDPv4 does not remove the shared-memory transport under
        # ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, so the earlier UDP-only runs used it too.)
        # A late safe state while it did publish (engaged commands after the force stopped)
        # fails at once (below, for every kill).
        rep.append(f'the controller was held up after the plant_sim SIGKILL: no command at all '
                   f'for {1000 * delay:.0f} ms, then safe (stale_force); no engaged command '
                   f'without a force sample (cause: Fast DDS SHM transport, publish() blocked on '
                   f'a port mutex the killed peer held)')
    # No engaged command later than the watchdog after the last sample could have been taken
    # (its stamp is at most `gone`; a sample older than watchdog_timeout on arrival is refused;
    # 10 ms for the step itself). Engaged commands after the last sample this test received but
    # within that bound come from samples this test did not get: it subscribes best effort, and
    # a SIGKILL inside publish() reaches some subscribers and not others (1-2 such commands in
    # most runs, stamped before the kill; a fresh clone failed the earlier check, which counted
    # them as engaged without a force sample when the 1 s stall followed).
    engaged = [c for c in lp.cmd if c[0] > last_force and not c[2]]
    late = [c for c in engaged if c[0] > gone + watchdog + 0.01]
    assert not late, (f'engaged commands {1000 * (late[0][0] - gone):.0f} ms after plant_sim '
                      f'exited', late[:3])
    if engaged:
        dt_kill = 1000 * (engaged[-1][0] - gone)
        rep.append(f'{len(engaged)} engaged command(s) after the last force sample this test '
                   f'received, the last stamped {abs(dt_kill):.1f} ms '
                   f'{"before" if dt_kill < 0 else "after"} the kill (from samples this test '
                   f'did not get)')
    assert lp.procs['controller'].poll() is None
    n0 = len(lp.state)
    lp.start('plant_sim')
    ok, t = lp.wait_tracking(30.0)
    assert ok, 'plant_sim restart: loop did not re-engage'
    approach = any(s[1] < SETPOINT - 1.0 and not s[3] for s in lp.state[n0:])
    rep.append(f'plant_sim restart: tracking again {t:.2f} s after the start, soft-touch approach '
               f'seen: {approach}')
    _recover(lp, 'plant_sim restart', rep)
    print('\n' + '\n'.join(rep))
