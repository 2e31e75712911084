"""ROS-free part of the ``plant_sim`` node.

Its parameters, their one mapping onto :class:`~flap_force_sim.params.PlantParams`, its own
cross-field rules, the valve-command rules and the wall-clock catch-up bookkeeping. The node
(:mod:`flap_force_sim.plant_sim_node`) only converts between these and ROS messages, parameters
and timers.

Physical parameters carry their :class:`PlantParams` field and the factor from the parameter's
unit to SI (``ParamSpec(field=..., scale=...)``); their defaults are read from ``PlantParams()``
(:meth:`ParamSpec.with_default_from`), so a default is written once, in the core.
"""
from __future__ import annotations

import dataclasses
import math

from flap_force_common.params import ParamSpec, config_from_values
from flap_force_common.realtime import rt_priority_spec

from .contact_patch import PATCH_CHOICES
from .params import PlantParams

__all__ = ['SPECS', 'SPECS_BY_NAME', 'PHYSICAL', 'SETTER_PARAMS', 'REBUILD_PARAMS',
           'params_from_file', 'plant_params_from_values', 'specs_for', 'check_node_values',
           'new_stats', 'catch_up', 'valve_command', 'applied_fault', 'FAULT_PARAMS', 'Faults',
           'holding_voltage']

_D = PlantParams()


def _physical(name, description, unit, lo=None, hi=None, **kw) -> ParamSpec:
    """Make a parameter mapped onto a PlantParams field, default read from ``PlantParams()``."""
    return ParamSpec(name, None, description, unit, lo, hi, **kw).with_default_from(_D)


#: Parameters of the node. Physical ones map onto :class:`PlantParams` fields (``field``,
#: ``scale``); their defaults are replaced by the values of ``params_file`` when one is given.
SPECS = [
    ParamSpec('params_file', '',
              "Optional YAML file of the core's PlantParams (SI units, flat mapping, optional "
              'top-level key "plant"); the parameters below given explicitly override it, the '
              "others take its values. Empty: the core's defaults.", read_only=True),
    ParamSpec('seed', 0, 'Seed of the sensor-noise generator.', '-', 0, 2**31 - 1, read_only=True),
    _physical('sensor_rate', 'Sensor sample and publish rate (the timer rate).', 'Hz',
              100.0, 5000.0, read_only=True),
    ParamSpec('dt_sim', 1e-4, 'Largest RK4 sub-step of the plant integration (the core shortens '
              'it further where its fastest pole needs it for stability).', 's', 1e-6, 1e-3,
              read_only=True),
    ParamSpec('frame_id', 'tool_contact', 'header.frame_id of force, chamber_pressure and '
              'cylinder_state.', read_only=True),
    ParamSpec('command_timeout', 0.1, 'Valve watchdog: with no valve_command for longer than '
              'this the valve goes to its safe state (0 V, exhaust).', 's', 0.001, 60.0),
    ParamSpec('max_catchup', 0.05, 'Longest wall-time interval one timer tick integrates; a '
              'longer gap is an overrun and its excess is dropped.', 's', 0.001, 1.0),
    ParamSpec('diagnostics_period', 1.0, 'Period of the /diagnostics output.', 's', 0.05, 60.0),
    _physical('tilt_angle', "A-axis angle between the cylinder's "
              'extension direction and the downward vertical (90: horizontal, no gravity load; 0: '
              'pointing down). Ignored while tilt_from_joint_states is true.', 'deg', -180.0, 180.0,
              scale=math.pi / 180.0),
    _physical('supply_pressure', 'Supply pressure, absolute (must exceed the atmosphere '
              'plus the supply ripple).', 'Pa', 0.0, 2.0e6, field='p_supply'),
    _physical('waviness_amplitude', 'Amplitude of the surface waviness along the '
              'cylinder axis.', 'm', 0.0, 0.005),
    _physical('waviness_wavelength', 'Wavelength of the surface waviness along '
              'the path.', 'm', 1e-5, 1.0),
    _physical('feed_speed', 'Feed speed of the wheel along the path (sets the waviness '
              'frequency feed/wavelength).', 'm/s', 0.0, 1.0),
    _physical('wear_rate', 'Flap-wheel radius loss rate.', 'm/s', 0.0, 1e-3),
    _physical('sensor_noise', 'White noise on the force samples, RMS.', 'N', 0.0,
              100.0, field='sensor_noise_rms'),
    _physical('sensor_bias', 'Constant offset of the force sensor.', 'N', -1000.0, 1000.0),
    _physical('pressure_noise', 'White noise on the chamber-pressure samples, '
              'RMS (its square is the published variance).', 'Pa', 0.0, 1e5,
              field='pressure_noise_rms'),
    _physical('curvature_radius', 'Signed workpiece curvature radius at the contact '
              '(> 0 convex, < 0 concave, inf flat), used while follow_setpoint_curvature is '
              'false or before the first setpoint.', 'mm', allow_inf=True, scale=1e-3),
    ParamSpec('initial_gap', 0.0, 'Distance of the wheel from the surface at start-up and after '
              'reset (0: touching with zero force).', 'm', 0.0, 0.05),
    ParamSpec('follow_setpoint_curvature', True, 'Take the curvature radius at the contact '
              'from force_setpoint.curvature_radius (stands in for the blade geometry), or, with '
              'path_file, from that path at force_setpoint.arc_length.'),
    ParamSpec('path_file', '', 'CNC path file (CSV, as the setpoint generator reads it) whose '
              'curvature the contact takes at force_setpoint.arc_length while '
              'follow_setpoint_curvature is true, as set by contact_patch; give the file the '
              'setpoint generator runs. Empty: the radius of force_setpoint at a point.',
              read_only=True),
    ParamSpec('contact_patch', 'hertz', "With path_file: 'hertz' averages the path's curvature "
              "over the contact's Hertz patch (half-width sqrt(R_bg d) at the present "
              "interference, weighted by the Hertz pressure), as a wheel pressing on the patch "
              "feels it; 'point' takes the path's curvature at the contact point.",
              choices=PATCH_CHOICES),
    ParamSpec('tilt_from_joint_states', False, 'Take the tilt from the A-axis joint of '
              'joint_states instead of the tilt_angle parameter.'),
    ParamSpec('tilt_joint', 'A', 'Name of the A-axis joint in joint_states (position in rad).'),
    ParamSpec('tilt_joint_offset', 90.0, 'Tilt angle when the A joint reads 0: tilt = A + offset.',
              'deg', -360.0, 360.0),
    # fault injection (defaults: no fault), see Faults
    ParamSpec('fault_valve_stuck', False, 'Fault injection: the valve spool freezes at its current '
              'opening and ignores valve_command and the command watchdog until cleared.'),
    ParamSpec('fault_leak_factor', 1.0, 'Fault injection: factor on the chamber leak coefficient '
              '(1: no fault).', '-', 1.0, 100.0),
    ParamSpec('fault_sensor_offset_rate', 0.0, 'Fault injection: drift rate of an offset added to '
              'the force samples (0: no drift; setting 0 also clears the drifted offset, as do '
              'reset and a re-zeroed sensor).', 'N/s', -1000.0, 1000.0),
    rt_priority_spec("the simulator's process (every thread)"),
]
#: The fault-injection parameters (applied by :class:`Faults`, not mapped onto PlantParams).
FAULT_PARAMS = frozenset({'fault_valve_stuck', 'fault_leak_factor', 'fault_sensor_offset_rate'})
SPECS_BY_NAME = {s.name: s for s in SPECS}
#: The physical parameters: those whose field is one of :class:`PlantParams`.
PHYSICAL = frozenset(s.name for s in SPECS
                     if s.field_name in {f.name for f in dataclasses.fields(PlantParams)})
#: Parameters the core can change on the running plant through a setter; the other physical ones
#: (sensor noise and bias, pressure noise) are applied by rebuilding the core with the state kept.
SETTER_PARAMS = frozenset({'tilt_angle', 'supply_pressure', 'waviness_amplitude',
                           'waviness_wavelength', 'feed_speed', 'wear_rate', 'curvature_radius'})
REBUILD_PARAMS = frozenset({'sensor_noise', 'sensor_bias', 'pressure_noise'})


def params_from_file(path: str) -> PlantParams:
    """Read the node's starting PlantParams: ``PlantParams()`` for an empty ``path``.

    Raises
    ------
    ValueError
        Naming ``params_file`` when the file cannot be read or holds invalid parameters.
    """
    if not path:
        return PlantParams()
    try:
        return PlantParams.from_yaml(path)
    except OSError as exc:
        raise ValueError(f'params_file: cannot read {path!r}: {exc.strerror or exc}') from None
    except ValueError as exc:
        raise ValueError(f'params_file: {exc}') from None


def plant_params_from_values(base: PlantParams, values) -> PlantParams:
    """PlantParams with the node's physical parameters applied (unit conversion to SI).

    Parameters
    ----------
    base : PlantParams
        Parameters the node started from (core defaults or ``params_file``).
    values : mapping
        Node parameter name -> value in the node's units (deg, mm, Pa, m, m/s, N, Hz); names
        that are not physical (:data:`PHYSICAL`) are ignored.

    Returns
    -------
    PlantParams

    Raises
    ------
    ValueError
        With the core's reason (``PlantParams.validate``) when the combination is invalid.
    """
    return config_from_values(PlantParams, values, SPECS, base=base)


def specs_for(base: PlantParams) -> list:
    """Return the node's parameter specs with the physical defaults taken from ``base``."""
    return [s.with_default_from(base) if s.name in PHYSICAL else s for s in SPECS]


def check_node_values(values, params: PlantParams) -> str | None:
    """Cross-field rules of the node's own parameters (the core checks the physical ones)."""
    period = 1.0 / values['sensor_rate']
    if values['max_catchup'] < period:
        return (f"max_catchup ({values['max_catchup']} s) must be at least one sensor period "
                f"({period:.6g} s)")
    if values['command_timeout'] < period:
        return (f"command_timeout ({values['command_timeout']} s) must be at least one sensor "
                f"period ({period:.6g} s)")
    if values['initial_gap'] > params.surface_position:
        return (f"initial_gap ({values['initial_gap']} m) would put the slide behind its retracted "
                f"end: surface_position is {params.surface_position} m")
    return None


def new_stats() -> dict:
    """Return cleared counters of the node.

    ``ticks``, ``late_ticks``, ``overruns``, ``dropped_time`` [s], ``timeouts``,
    ``bad_commands``, ``commands``.
    """
    return {'ticks': 0, 'late_ticks': 0, 'overruns': 0, 'dropped_time': 0.0,
            'timeouts': 0, 'bad_commands': 0, 'commands': 0}


def catch_up(dt: float, period: float, max_catchup: float, stats: dict) -> float:
    """Wall time [s] one timer tick integrates, with its counters updated in ``stats``.

    A tick counts in ``ticks``; one later than twice the ``period`` also in ``late_ticks``; a gap
    ``dt`` longer than ``max_catchup`` is an overrun (``overruns``): only ``max_catchup`` is
    integrated and the excess is added to ``dropped_time`` (the plant falls behind the wall clock
    rather than integrating one huge step).
    """
    stats['ticks'] += 1
    if dt > 2.0 * period:
        stats['late_ticks'] += 1
    if dt > max_catchup:
        stats['overruns'] += 1
        stats['dropped_time'] += dt - max_catchup
        dt = max_catchup
    return dt


def stale_after_pause(gap: float, stamp_age: float, command_timeout: float) -> bool:
    """Whether a tick that ends a pause must time the held command out.

    While this process is held up (a tick ``gap`` [s] since the previous one longer than
    ``command_timeout`` [s]: the machine starved it, or a DDS publish blocked on a dead peer's
    lock), the commands sent meanwhile wait in the subscription's queue and are taken when it
    resumes: their arrival times then say nothing about when they were sent, and a controller
    that died during the pause would look alive for one more ``command_timeout``. The newest
    command's header stamp does say it: ``stamp_age`` [s] on the node's clock. Stale (True) when
    the pause outlasted the watchdog and the newest command is older than ``command_timeout`` by
    its stamp (NaN: unknown, stale); after a normal tick (False) the arrival-time watchdog rules.
    """
    return gap > command_timeout and not stamp_age <= command_timeout


def valve_command(voltage: float, safe_state: bool, fault: str, u_safe: float):
    """Apply the valve-command rules: ``(voltage [V], valve state, fault text)`` of a command.

    A non-finite voltage is a ``bad_command`` and ``safe_state`` a ``commanded_safe``, both holding
    ``u_safe``; otherwise the valve is ``active`` at ``voltage``.
    """
    if not math.isfinite(voltage):
        return u_safe, 'bad_command', f'non-finite voltage {voltage!r}'
    if safe_state:
        return u_safe, 'commanded_safe', fault
    return voltage, 'active', ''


def applied_fault(valve_state: str, command_fault: str = '') -> str:
    """``fault`` text of a ``valve_applied`` message for a valve state ('' while ``active``).

    ``commanded_safe`` carries the controller's own fault name (``valve_state`` when it gave
    none), ``timeout`` is ``command_timeout``, the others (``waiting``, ``bad_command``) their
    state's name.
    """
    if valve_state == 'active':
        return ''
    if valve_state == 'commanded_safe':
        return command_fault or valve_state
    if valve_state == 'timeout':
        return 'command_timeout'
    return valve_state


def holding_voltage(params: PlantParams, valve_area: float) -> float:
    """Valve voltage [V] whose steady-state area is ``valve_area`` [m^2] (the inverse of S_cmd(U)).

    Held, it keeps the spool where it is: the stuck-valve fault.
    """
    if valve_area > 0.0:
        k_in = params.valve_area_max / (params.u_max - params.u_deadband_high)
        return min(params.u_deadband_high + valve_area / k_in, params.u_max)
    if valve_area < 0.0:
        k_ex = params.valve_area_max / (params.u_deadband_low - params.u_min)
        return max(params.u_deadband_low + valve_area / k_ex, params.u_min)
    return 0.5 * (params.u_deadband_low + params.u_deadband_high)


class Faults:
    """Injected plant faults of the node, ROS-free; the defaults are no fault.

    * valve stuck: :meth:`voltage` returns the voltage that holds the spool at the area it had
      when the fault was set, whatever is commanded (commands and the watchdog have no effect);
    * leak factor: the plant's leak coefficient is ``factor * params.leak_coefficient``;
    * sensor offset drift: :meth:`advance` grows :attr:`offset` [N] by ``rate * dt``; the node
      adds it to the published force. A rate of 0 clears the offset.

    With no fault set, :meth:`voltage` returns the command unchanged and :attr:`offset` is 0.0,
    so the plant runs bit-identically.
    """

    def __init__(self):
        self.valve_stuck = False
        self.stuck_voltage = math.nan
        self.leak_factor = 1.0
        self.offset_rate = 0.0
        self.offset = 0.0

    def apply(self, values, plant, params: PlantParams) -> list:
        """Apply the fault parameters in ``values`` to ``plant``; return the changed names."""
        changed = []
        stuck = bool(values.get('fault_valve_stuck', False))
        if stuck != self.valve_stuck:
            self.valve_stuck = stuck
            self.stuck_voltage = (holding_voltage(params, float(plant.state[0, 0])) if stuck
                                  else math.nan)
            changed.append('fault_valve_stuck')
        factor = float(values.get('fault_leak_factor', 1.0))
        if factor != self.leak_factor:
            self.leak_factor = factor
            plant.set_leak_coefficient(factor * params.leak_coefficient)
            changed.append('fault_leak_factor')
        rate = float(values.get('fault_sensor_offset_rate', 0.0))
        if rate != self.offset_rate:
            self.offset_rate = rate
            if rate == 0.0:
                self.offset = 0.0
            changed.append('fault_sensor_offset_rate')
        return changed

    def voltage(self, commanded: float) -> float:
        """Voltage the valve sees [V]: the command, or the stuck spool's holding voltage."""
        return self.stuck_voltage if self.valve_stuck else commanded

    def advance(self, dt: float) -> None:
        """Grow the sensor offset by ``offset_rate * dt`` [N]."""
        if self.offset_rate:
            self.offset += self.offset_rate * dt

    def active(self) -> list:
        """Names of the active faults with their values, for /diagnostics."""
        out = []
        if self.valve_stuck:
            out.append(f'valve stuck at {self.stuck_voltage:.3f} V')
        if self.leak_factor != 1.0:
            out.append(f'leak x{self.leak_factor:g}')
        if self.offset_rate or self.offset:
            out.append(f'sensor offset drift {self.offset_rate:g} N/s ({self.offset:.2f} N)')
        return out
