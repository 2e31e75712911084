"""``plant_sim`` node: the pneumatic polishing-force plant run against the wall clock.

A thin ROS 2 layer over the ROS-free core :class:`flap_force_sim.plant.PneumaticPlant`. A timer at
the sensor rate advances the plant by the wall time elapsed since the previous tick (RK4 sub-steps
of at most ``dt_sim`` inside the core), holding the last valve command (zero-order hold), and
publishes what the cell's sensors would report:

* ``force`` (``geometry_msgs/WrenchStamped``): the force-sensor sample in ``wrench.force.z`` [N],
  read at the tick (as a DAQ reads its input at each exchange) and stamped with the instant the
  plant was advanced to;
* ``chamber_pressure`` (``sensor_msgs/FluidPressure``): chamber pressure, absolute [Pa], with the
  variance of the simulated pressure noise [Pa^2];
* ``cylinder_state`` (``sensor_msgs/JointState``): one prismatic joint ``spindle_slide``, position
  [m] and velocity [m/s];
* ``valve_applied`` (``flap_force_msgs/ValveCommand``): the voltage the valve side applied, stamped
  when it began to act: each tick integrates the interval since the previous tick with the voltage
  held then, so the message is stamped at the previous tick (the force sample's stamp one tick
  earlier); ``safe_state`` set, with the reason in ``fault``, while the valve is held safe. What
  the commissioning fit replays (``identify_plant``): the true input timing, without the transport
  and scheduling jitter between the controller's stamp and the tick that took the command;
* ``/diagnostics`` about once per ``diagnostics_period`` and at once on a valve fault.

Wall-clock stepping with bounded catch-up: a tick integrates
``dt = min(t_wall - t_prev, max_catchup)``. A tick later than twice the period counts as *late*;
a gap longer than ``max_catchup`` is an *overrun*: the excess wall time is dropped (the plant falls
behind the wall clock rather than integrating one huge step) and added to ``dropped_time``. Both
counts are on ``/diagnostics``.

Valve command: ``valve_command`` (``flap_force_msgs/ValveCommand``) sets the held voltage [V]. A
command with ``safe_state`` set or a non-finite voltage applies the valve's safe state (``u_min`` =
0 V: chamber exhausted, no force). Watchdog: when no command has arrived for longer than
``command_timeout`` [s] (measured on the node's steady clock at reception), the valve goes to its
safe state and ``/diagnostics`` reports ERROR until the next command arrives; before the first
command the valve is in its safe state too.

The workpiece curvature at the contact comes from ``force_setpoint.curvature_radius`` [mm] when
``follow_setpoint_curvature`` is true, otherwise from the ``curvature_radius`` parameter [mm]. The
A-axis tilt comes from the joint ``tilt_joint`` of ``joint_states`` [rad] plus ``tilt_joint_offset``
when ``tilt_from_joint_states`` is true, otherwise from the ``tilt_angle`` parameter [deg].

Service ``~/reset`` (``std_srvs/Trigger``): back to rest (valve exhausted, chamber at atmosphere,
wheel ``initial_gap`` [m] from the surface, wear and waviness phase zero), counters cleared.

The parameters, their mapping onto the core's ``PlantParams``, the cross-field rules and the
catch-up bookkeeping are ROS-free (:mod:`flap_force_sim.plant_sim_core`); this module only converts.
"""
from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState
from std_srvs.srv import Trigger

from flap_force_common import ros as rc
from flap_force_msgs.msg import ForceSetpoint, ValveCommand

from . import plant_sim_core as core
from .contact_patch import ContactPatch, felt_radius
from .params import PlantParams
from .plant import PneumaticPlant
from .plant_sim_core import SPECS, SPECS_BY_NAME, specs_for

__all__ = ['PlantSimNode', 'SPECS', 'SPECS_BY_NAME', 'main']

#: Name of the slide joint in ``cylinder_state``.
SLIDE_JOINT = 'spindle_slide'


def _read_params_file(node: Node) -> PlantParams:
    spec = SPECS_BY_NAME['params_file']
    path = node.declare_parameter(spec.name, spec.default, spec.descriptor()).value
    return core.params_from_file(path)


class PlantSimNode(Node):
    """Simulated pneumatic polishing-force plant, stepped against the wall clock.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Raises
    ------
    ValueError
        When the start-up parameters are invalid (range, or the core's cross-field reason).

    Attributes
    ----------
    plant : PneumaticPlant
        The running core (one plant).
    params : PlantParams
        The configuration the parameter server shows, in SI units.
    stats : dict
        Counters: ``ticks``, ``late_ticks``, ``overruns``, ``dropped_time`` [s], ``timeouts``,
        ``bad_commands``, ``commands``.
    """

    def __init__(self, **kwargs):
        super().__init__('plant_sim', **kwargs)
        base = _read_params_file(self)
        self._base = base
        self.specs = [s for s in specs_for(base) if s.name != 'params_file']
        self.specs_by_name = {s.name: s for s in self.specs}
        self.values = rc.declare(self, self.specs)
        self.params = core.plant_params_from_values(base, self.values)
        reason = core.check_node_values(self.values, self.params)
        if reason:
            raise ValueError(reason)
        self._rebuilds = 0
        self.plant = PneumaticPlant(self.params, seed=self.values['seed'],
                                    dt_sim=self.values['dt_sim'])
        self.plant.reset(gap=self.values['initial_gap'])
        self.faults = core.Faults()
        self.faults.apply(self.values, self.plant, self.params)
        self.period = 1.0 / self.values['sensor_rate']
        self.frame_id = self.values['frame_id']

        # valve state
        self.u_safe = self.params.u_min
        self._u_cmd = self.u_safe
        self._cmd_safe = True
        self._cmd_fault = ''
        self._last_cmd_wall = None
        self._last_cmd_plant = 0.0     # plant time when the last command arrived [s]
        self._last_cmd_stamp = math.nan   # its header stamp [s, the node's clock]
        self.timeout_at = None         # steady-clock time the watchdog last tripped [s]
        #: Plant time the last command was integrated for before the watchdog tripped [s]: what
        #: the simulated valve held, whatever the wall clock did (a stalled process pauses the
        #: simulation with it: the ticks, and the plant, stop together).
        self.held_plant_time = math.nan
        self.valve_state = 'waiting'   # waiting | active | commanded_safe | bad_command | timeout
        # runtime inputs from topics
        self._setpoint_curv = None     # [m] from force_setpoint
        self._joint_tilt = None        # [rad] from joint_states, offset applied
        self._curv_m = self.params.curvature_radius
        self._tilt_rad = self.params.tilt_angle
        self._patch = None             # the path's curvature, with path_file
        self._patch_half_width = 0.0   # half-width of the last patch averaged over [m]
        if self.values['path_file']:
            from flap_force_common.path import PolishPath
            self._patch = ContactPatch.from_path(PolishPath.from_csv(self.values['path_file']))
        self._input_warning = ''
        self._clear_stats()

        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)

        qos = rc.SENSOR_QOS
        self.pub_force = self.create_publisher(WrenchStamped, 'force', qos)
        self.pub_pressure = self.create_publisher(FluidPressure, 'chamber_pressure', qos)
        self.pub_cyl = self.create_publisher(JointState, 'cylinder_state', qos)
        self.pub_applied = self.create_publisher(ValveCommand, 'valve_applied', qos)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', rc.DIAGNOSTICS_QOS)
        self.create_subscription(ValveCommand, 'valve_command', self._on_command, qos)
        self.create_subscription(ForceSetpoint, 'force_setpoint', self._on_setpoint,
                                 rc.SETPOINT_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_joint_states, 10)
        self.create_service(Trigger, '~/reset', self._on_reset)

        self._msg_force = WrenchStamped()
        self._msg_force.header.frame_id = self.frame_id
        self._msg_p = FluidPressure()
        self._msg_p.header.frame_id = self.frame_id
        self._msg_cyl = JointState()
        self._msg_cyl.header.frame_id = self.frame_id
        self._msg_cyl.name = [SLIDE_JOINT]
        self._msg_applied = ValveCommand()
        self._msg_applied.header.frame_id = self.frame_id
        self._prev_stamp = None        # stamp of the previous tick (start of this tick's interval)

        self._last_wall = time.monotonic()
        self._wall0 = self._last_wall
        self._plant_t0 = self.plant.time
        self.timer = self.create_timer(self.period, self._tick)
        self.diag_timer = self.create_timer(self.values['diagnostics_period'],
                                            self.publish_diagnostics)
        self.scheduling = rc.apply_rt_priority(self, self.values['rt_priority'])

    # ------------------------------------------------------------------------------ parameters
    def _on_set(self, params):
        changed, reason = rc.changed_values(self.specs_by_name, params)
        if reason:
            return rc.result(reason)
        candidate = {**self.values, **changed}
        try:
            plant_params = core.plant_params_from_values(self._base, candidate)
        except ValueError as exc:
            return rc.result(str(exc))
        return rc.result(core.check_node_values(candidate, plant_params))

    def _post_set(self, params):
        changed, _ = rc.changed_values(self.specs_by_name, params)
        changed = {k: v for k, v in changed.items() if v != self.values.get(k)}
        if not changed:
            return
        self.values.update(changed)
        self.params = core.plant_params_from_values(self._base, self.values)
        if core.REBUILD_PARAMS & changed.keys():
            self._rebuild_plant()
        p = self.params
        if changed.keys() & {'waviness_amplitude', 'waviness_wavelength', 'feed_speed'}:
            self.plant.set_waviness(p.waviness_amplitude, p.waviness_wavelength, p.feed_speed)
        if 'wear_rate' in changed:
            self.plant.set_wear(rate=p.wear_rate)
        if 'supply_pressure' in changed:
            self.plant.set_supply_pressure(p.p_supply)
        if changed.keys() & {'tilt_angle', 'tilt_from_joint_states', 'tilt_joint',
                             'tilt_joint_offset'}:
            if 'tilt_joint' in changed or 'tilt_joint_offset' in changed:
                self._joint_tilt = None  # wait for the next joint_states with the new meaning
            self._apply_tilt()
        if changed.keys() & {'curvature_radius', 'follow_setpoint_curvature'}:
            self._apply_curvature()
        if core.FAULT_PARAMS & changed.keys():
            for name in self.faults.apply(self.values, self.plant, self.params):
                self.get_logger().warning(f'fault injection: {name} = {self.values[name]}')
            self.publish_diagnostics()
        if 'diagnostics_period' in changed:
            self.destroy_timer(self.diag_timer)
            self.diag_timer = self.create_timer(self.values['diagnostics_period'],
                                                self.publish_diagnostics)

    def _rebuild_plant(self):
        """Rebuild the core with new sensor parameters, keeping state, time and runtime settings.

        The core has no setters for the sensor noise and bias, so a new :class:`PneumaticPlant`
        takes over the old one's state. Kept: state, time, tilt, supply, curvature, wear. Not kept:
        the phase of a running surface waviness (restarts at 0) and the noise sequence (reseeded
        with ``[seed, n_rebuilds]``).
        """
        old = self.plant
        self._rebuilds += 1
        new = PneumaticPlant(self.params, seed=[self.values['seed'], self._rebuilds],
                             dt_sim=self.values['dt_sim'])
        new.reset(t0=old.time)
        new.state = old.state
        new.set_tilt_angle(old.tilt_angle)
        new.set_curvature_radius(old.curvature_radius)
        new.set_wear(rate=self.params.wear_rate, wear=old.wear)
        if self.faults.leak_factor != 1.0:
            new.set_leak_coefficient(self.faults.leak_factor * self.params.leak_coefficient)
        self.plant = new

    def _apply_tilt(self):
        if self.values['tilt_from_joint_states'] and self._joint_tilt is not None:
            tilt = self._joint_tilt
        else:
            tilt = self.params.tilt_angle
        if tilt != self._tilt_rad:
            self.plant.set_tilt_angle(tilt)
            self._tilt_rad = tilt

    def _apply_curvature(self):
        if self.values['follow_setpoint_curvature'] and self._setpoint_curv is not None:
            radius = self._setpoint_curv
        else:
            radius = self.params.curvature_radius
        if radius != self._curv_m:
            try:
                self.plant.set_curvature_radius(radius)
            except ValueError as exc:
                self._input_warning = (f'curvature radius {radius!r} m refused by the contact '
                                       f'model: {exc}')
                self.get_logger().warning(self._input_warning, throttle_duration_sec=5.0)
                return
            self._curv_m = radius

    # ------------------------------------------------------------------------------ inputs
    def _on_command(self, msg: ValveCommand):
        self._last_cmd_wall = time.monotonic()
        self._last_cmd_plant = self.plant.time
        self._last_cmd_stamp = rc.stamp_to_sec(msg.header.stamp)
        self.stats['commands'] += 1
        was = self.valve_state
        self._u_cmd, self.valve_state, self._cmd_fault = core.valve_command(
            msg.voltage, msg.safe_state, msg.fault, self.u_safe)
        if self.valve_state == 'bad_command':
            self.stats['bad_commands'] += 1
            if was != 'bad_command':
                self.publish_diagnostics()

    def _on_setpoint(self, msg: ForceSetpoint):
        if self._patch is not None:
            s_mm = msg.arc_length
            if not math.isfinite(s_mm):
                self._input_warning = f'force_setpoint.arc_length {s_mm!r} mm ignored'
                self.get_logger().warning(self._input_warning, throttle_duration_sec=5.0)
                return
            radius, self._patch_half_width = felt_radius(
                self._patch, s_mm * 1e-3, self.plant.contact_models[0],
                float(self.plant.deformation[0]), self._patch_half_width,
                self.values['contact_patch'])
            self._setpoint_curv = float(radius)
            if self.values['follow_setpoint_curvature']:
                self._apply_curvature()
            return
        r_mm = msg.curvature_radius
        if math.isnan(r_mm) or r_mm == 0.0:
            self._input_warning = (f'force_setpoint.curvature_radius {r_mm!r} mm ignored '
                                   f'(use inf for flat)')
            self.get_logger().warning(self._input_warning, throttle_duration_sec=5.0)
            return
        self._setpoint_curv = math.inf if math.isinf(r_mm) else r_mm * 1e-3
        if self.values['follow_setpoint_curvature']:
            self._apply_curvature()

    def _on_joint_states(self, msg: JointState):
        name = self.values['tilt_joint']
        try:
            i = list(msg.name).index(name)
            a = float(msg.position[i])
        except (ValueError, IndexError):
            return
        if not math.isfinite(a):
            return
        self._joint_tilt = a + math.radians(self.values['tilt_joint_offset'])
        if self.values['tilt_from_joint_states']:
            self._apply_tilt()

    def _on_reset(self, request, response):
        try:
            self.plant.reset(gap=self.values['initial_gap'])
        except ValueError as exc:
            response.success = False
            response.message = str(exc)
            return response
        self._clear_stats()
        self.faults.offset = 0.0
        self._last_cmd_plant = self.plant.time
        self._last_wall = time.monotonic()
        self._wall0 = self._last_wall
        self._plant_t0 = self.plant.time
        self._prev_stamp = None
        response.success = True
        response.message = (f'plant at rest, {self.values["initial_gap"]} m from the surface, '
                            f'valve exhausted')
        return response

    # ------------------------------------------------------------------------------ stepping
    def _clear_stats(self):
        self.stats = core.new_stats()
        self._work_sum = 0.0
        self._work_max = 0.0
        self._work_n = 0
        self._win_ticks = 0
        self._win_wall = time.monotonic()
        self.publish_rate = math.nan

    def command_age(self, now: float | None = None) -> float:
        """Seconds since the last valve_command arrived (inf before the first one) [s]."""
        if self._last_cmd_wall is None:
            return math.inf
        return (time.monotonic() if now is None else now) - self._last_cmd_wall

    def _tick(self):
        now = time.monotonic()
        t_ros = self.get_clock().now()
        stamp = t_ros.to_msg()   # the instant the plant is advanced to
        st = self.stats
        gap = now - self._last_wall
        dt = core.catch_up(gap, self.period, self.values['max_catchup'], st)
        self._last_wall = now
        self._win_ticks += 1
        # watchdog: by the last command's arrival; after a pause of this process by its stamp
        timeout = self.values['command_timeout']
        if self._last_cmd_wall is not None and self.valve_state != 'timeout':
            age = now - self._last_cmd_wall
            paused = (self.valve_state == 'active' and core.stale_after_pause(
                gap, t_ros.nanoseconds * 1e-9 - self._last_cmd_stamp, timeout))
            if age > timeout or paused:
                self.valve_state = 'timeout'
                self._u_cmd = self.u_safe
                self.timeout_at = now
                # checked before this tick steps the plant: the last command acted up to now
                self.held_plant_time = self.plant.time - self._last_cmd_plant
                st['timeouts'] += 1
                why = (f'no valve_command for {age:.3f} s > command_timeout {timeout} s' if not
                       paused or age > timeout else
                       f'this process was held up for {gap:.3f} s > command_timeout {timeout} s '
                       f'and the newest valve_command is older than that by its stamp')
                self.get_logger().warning(
                    f'{why}: valve in safe state (0 V, exhaust); the last command acted for '
                    f'{self.held_plant_time:.4f} s of plant time')
                self.publish_diagnostics()
        if dt > 0.0:
            self.faults.advance(dt)
            self.plant.step(self.faults.voltage(self._u_cmd), dt)
        try:
            self._publish_measurement(stamp)
        except Exception:  # noqa: BLE001 - a shutdown racing the tick invalidates the publishers
            if self.context.ok():
                raise
            return
        work = time.monotonic() - now
        self._work_sum += work
        self._work_n += 1
        if work > self._work_max:
            self._work_max = work

    def _publish_measurement(self, stamp):
        m = self.plant.sample()   # the sensors read at this tick, whatever its jitter
        f = self._msg_force
        f.header.stamp = stamp
        f.wrench.force.z = float(m.force[0]) + self.faults.offset
        self.pub_force.publish(f)
        p = self._msg_p
        p.header.stamp = stamp
        p.fluid_pressure = float(m.pressure[0])
        p.variance = self.params.pressure_noise_rms ** 2
        self.pub_pressure.publish(p)
        c = self._msg_cyl
        c.header.stamp = stamp
        c.position = [float(m.position[0])]
        c.velocity = [float(m.velocity[0])]
        self.pub_cyl.publish(c)
        if self._prev_stamp is not None:
            a = self._msg_applied
            a.header.stamp = self._prev_stamp
            a.voltage = float(self._u_cmd)
            a.safe_state = self.valve_state != 'active'
            a.fault = core.applied_fault(self.valve_state, self._cmd_fault)
            self.pub_applied.publish(a)
        self._prev_stamp = stamp

    # ------------------------------------------------------------------------------ diagnostics
    def _valve_status(self):
        age = self.command_age()
        state = self.valve_state
        u = self._u_cmd
        if state == 'active':
            level, msg = rc.OK, f'holding {u:.3f} V'
        elif state == 'waiting':
            level, msg = rc.WARN, 'no valve_command yet: valve in safe state (0 V, exhaust)'
        elif state == 'commanded_safe':
            fault = f' (fault: {self._cmd_fault})' if self._cmd_fault else ''
            level, msg = rc.WARN, f'safe state commanded{fault}: valve exhausted'
        elif state == 'bad_command':
            level, msg = rc.ERROR, f'bad valve_command ({self._cmd_fault}): valve in safe state'
        else:
            level, msg = rc.ERROR, (f'command timeout: no valve_command for {age:.3f} s > '
                                    f'{self.values["command_timeout"]} s, valve in safe state '
                                    f'(0 V, exhaust)')
        injected = self.faults.active()
        if injected:
            level = max(level, rc.WARN)
            msg += '; injected faults: ' + ', '.join(injected)
        return rc.status(f'{self.get_name()}: valve', level, msg, hardware_id=self.get_namespace(),
                         values={'state': state, 'voltage': u, 'command_age': age,
                                 'injected_faults': ', '.join(injected),
                                 'command_timeout': self.values['command_timeout'],
                                 'held_plant_time': self.held_plant_time,
                                 'commands': self.stats['commands'],
                                 'timeouts': self.stats['timeouts'],
                                 'bad_commands': self.stats['bad_commands']})

    def _timing_status(self):
        st = self.stats
        now = time.monotonic()
        win = now - self._win_wall
        if win > 0.0 and self._win_ticks:
            self.publish_rate = self._win_ticks / win
        self._win_ticks = 0
        self._win_wall = now
        wall = now - self._wall0
        rtf = (self.plant.time - self._plant_t0) / wall if wall > 0 else math.nan
        mean_work = self._work_sum / self._work_n if self._work_n else math.nan
        rate = self.values['sensor_rate']
        level, msg = rc.OK, f'{self.publish_rate:.0f} Hz of {rate:.0f} Hz'
        if st['overruns']:
            level = rc.WARN
            msg += f'; {st["overruns"]} overruns, {st["dropped_time"]:.3f} s dropped'
        elif math.isfinite(self.publish_rate) and self.publish_rate < 0.9 * rate:
            level = rc.WARN
            msg += ' (below 90 % of the sensor rate)'
        if self.scheduling.refused:
            level = rc.WARN
            msg += f'; rt_priority {self.scheduling.requested} refused'
        return rc.status(f'{self.get_name()}: timing', level, msg, hardware_id=self.get_namespace(),
                         values={'sensor_rate': rate, 'publish_rate': self.publish_rate,
                                 'ticks': st['ticks'], 'late_ticks': st['late_ticks'],
                                 'overruns': st['overruns'], 'dropped_time': st['dropped_time'],
                                 'real_time_factor': rtf, 'tick_work_mean_us': mean_work * 1e6,
                                 'tick_work_max_us': self._work_max * 1e6,
                                 'dt_sim': self.values['dt_sim'],
                                 'scheduling': str(self.scheduling)})

    def _contact_status(self):
        d = float(self.plant.deformation[0])
        force = float(self.plant.true_force[0])
        state = 'contact' if d > 0.0 else 'clear'
        msg = (f'in contact, {d * 1e6:.1f} um, {force:.2f} N' if d > 0.0
               else f'clear of the surface by {-d * 1e3:.3f} mm')
        level = rc.OK
        if self._input_warning:
            level, msg = rc.WARN, f'{msg}; {self._input_warning}'
        return rc.status(f'{self.get_name()}: contact', level, msg,
                         hardware_id=self.get_namespace(),
                         values={'state': state, 'deformation': d, 'contact_force': force,
                                 'curvature_radius_mm': self._curv_m * 1e3,
                                 'contact_patch': (self.values['contact_patch']
                                                   if self._patch is not None else 'message'),
                                 'patch_half_width_mm': self._patch_half_width * 1e3,
                                 'tilt_angle_deg': math.degrees(self._tilt_rad),
                                 'supply_pressure': float(self.params.p_supply),
                                 'wear': float(self.plant.wear[0]),
                                 'chamber_pressure': float(self.plant.pressure[0]),
                                 'plant_time': self.plant.time})

    def publish_diagnostics(self):
        """Publish the valve, timing and contact statuses on ``/diagnostics`` now."""
        arr = rc.diagnostic_array(
            self, [self._valve_status(), self._timing_status(), self._contact_status()])
        self._input_warning = ''
        try:
            self.pub_diag.publish(arr)
        except Exception:  # noqa: BLE001 - a shutdown racing the timer invalidates the publisher
            if self.context.ok():
                raise


def main(args=None):
    """Console entry point ``plant_sim [--executor events|single] [--ros-args ...]``.

    ``--executor events`` (default) spins with rclpy's EventsExecutor, which costs about 40 % less
    CPU per 1 kHz tick than the SingleThreadedExecutor (docs/plant_sim.md); ``single`` is the
    classic one.
    """
    sys.exit(rc.main_with_executor('plant_sim', lambda: PlantSimNode(), args=args,
                                   specs=specs_for(PlantParams()), description=__doc__))


if __name__ == '__main__':
    main()
