"""Parameters of the ``controller`` node, ROS-free: one :class:`ParamSpec` per parameter, by group.

Each group maps onto one configuration dataclass (:data:`CONFIGS`) through
``config_from_values``, and each default is read from that dataclass (``nominal``: the simulated
cell's state form, :func:`default_nominal`), so a default is written once, in the core. The node
(:mod:`flap_force_control.nodes.controller_node`) declares these specs; ``param_docs`` and
``param_yaml`` make the README tables and the shipped config file from them.
"""
from __future__ import annotations

import math

from flap_force_common.params import ParamSpec
from flap_force_common.realtime import rt_priority_spec
from flap_force_control.controllers import (
    CONTROLLER_NAMES,
    ADRCConfig,
    AFSMCConfig,
    DeadbandConfig,
    NominalModel,
    PIDConfig,
    RateFilterConfig,
    SMCConfig,
)
from flap_force_control.supervisor import TRIGGERS, LoopConfig, SupervisorConfig

__all__ = ['CONFIGS', 'default_nominal', 'groups', 'specs']

_RT = rt_priority_spec("the controller's process (every thread)")


#: Configuration class of each parameter group (``loop``: the general parameters without a prefix).
CONFIGS = {'loop': LoopConfig, 'supervisor': SupervisorConfig, 'pid': PIDConfig, 'smc': SMCConfig,
           'afsmc': AFSMCConfig, 'valve': DeadbandConfig, 'rate_filter': RateFilterConfig,
           'nominal': NominalModel, 'adrc': ADRCConfig}


def default_nominal() -> NominalModel:
    """Return the nominal model of the simulated cell.

    The plant's state form at 60 N with default parameters.
    """
    from flap_force_sim.params import PlantParams
    from flap_force_sim.state_form import state_form
    return NominalModel.from_state_form(state_form(PlantParams(), 60.0))


def groups() -> dict[str, list[ParamSpec]]:
    """Return ``{group: [ParamSpec, ...]}`` (groups as in :data:`CONFIGS`).

    Every default is read from the group's configuration (class defaults; ``nominal``:
    :func:`default_nominal`).
    """
    def S(name, description, unit='', lo=None, hi=None, **kw):
        return ParamSpec(name, None, description, unit, lo, hi, **kw)
    inf = math.inf
    groups = {'loop': [
        S('controller_type', 'Active control law; switching at run time is bumpless.',
          choices=CONTROLLER_NAMES),
        S('trigger', "What runs the loop: 'sample' (each force sample, dt from the samples' "
          "stamps; the timer is the watchdog) or 'timer' (the timer at rate, the latest sample); "
          'switching at run time is bumpless.', choices=TRIGGERS),
        S('rate', "Control rate of the timer; with trigger 'sample' the nominal sample rate (dt "
          'clamp, late commands) and the rate of the watchdog.', 'Hz', 10.0, 5000.0,
          read_only=True),
        S('safe_voltage', 'Valve voltage of the safe state (full exhaust: no force).', 'V',
          0.0, 10.0),
        S('tilt_source', "Where the A-axis angle comes from: 'parameter' (tilt_angle) "
          "or 'joint_states'.", choices=('parameter', 'joint_states')),
        S('tilt_angle', 'A-axis angle of the spindle axis from down-vertical (90 = horizontal).',
          'deg', -180.0, 180.0, scale=math.pi / 180.0),
        S('a_axis_joint', 'Name of the A axis in joint_states (angle in rad).'),
        S('tool_mass', 'Mass outboard of the force sensor (its weight is removed from the '
          'reading).', 'kg', 0.0, 50.0),
        S('tare_samples', 'Samples averaged by the tare service.', '-', 1, 100000),
        S('frame_id', 'frame_id of the published messages.', read_only=True),
        S('setpoint_hold_max', 'Longest time the latest setpoint is carried forward with its '
          'rate and acceleration (between setpoint messages).', 's', 0.0, 1.0),
        S('rt_priority', _RT.description, _RT.unit, _RT.min, _RT.max, read_only=True),
    ], 'supervisor': [
        S('watchdog_timeout', 'Largest age of the latest force sample before the safe state.', 's',
          0.001, 10.0),
        S('force_limit', 'Force above which the valve goes to its safe state.', 'N', 1.0, 5000.0),
        S('force_min', "Lowest plausible raw reading (bottom of the compression sensor's range); "
          'below it: safe state, fault implausible_force (wiring or amplifier).', 'N',
          -5000.0, 0.0),
        S('future_stamp_tolerance', "How far a force sample's stamp may be ahead of its arrival "
          '(clock offset) before the sample is refused (bad_stamp).', 's', 0.0, 1.0),
        S('stroke_limit', 'Slide position beyond which the valve goes to its safe '
          'state (from cylinder_state).', 'm', 0.0, 10.0),
        S('soft_touch', 'Approach with approach_force until contact, then ramp.'),
        S('approach_force', 'Reference force while approaching the surface.', 'N', 0.1, 500.0),
        S('contact_threshold', 'Measured force that counts as contact '
          '(below approach_force).', 'N', 0.01, 500.0),
        S('ramp_rate', 'Rate at which the reference closes its gap to the setpoint after '
          "contact or a resume (on top of the setpoint's motion away from it).", 'N/s', 0.1,
          1e5),
        S('resume_hold', 'How long the measurement must be healthy before the loop '
          'resumes after a fault.', 's', 0.0, 60.0),
        S('contact_loss_time', 'With soft_touch: a force below contact_threshold for this long '
          '(setpoint >= approach_force) is a lift-off; the loop approaches again instead of '
          'pushing on the whole setpoint (0: off).', 's', 0.0, 10.0),
    ], 'pid': [
        S('pid.kp', 'PID proportional gain.', 'V/N', 0.0, 10.0),
        S('pid.ki', 'PID integral gain.', 'V/(N s)', 0.0, 1000.0),
        S('pid.kd', 'PID derivative gain (on the measurement).', 'V s/N', 0.0, 1.0),
        S('pid.derivative_tau', 'PID derivative filter time constant.', 's', 1e-5, 1.0),
        S('pid.anti_windup', 'PID anti-windup scheme.',
          choices=('back_calculation', 'conditional', 'none')),
        S('pid.tracking_gain', 'PID back-calculation tracking gain.', '1/s', 0.0, 1e4),
        S('pid.effort_min', 'PID extra lower effort limit about the neutral voltage '
          '(-inf: only the valve command limits).', 'V', -inf, 10.0, allow_inf=True),
        S('pid.effort_max', 'PID extra upper effort limit (inf: none).', 'V', -10.0, inf,
          allow_inf=True),
    ], 'smc': [
        S('smc.c1', 'SMC sliding-surface slope c1 (s = c1 e + de/dt).', '1/s', 0.01, 1e4),
        S('smc.k', 'SMC switching gain k.', 'N/s^2', 0.0, 1e8),
        S('smc.tau', 'SMC exponential reaching-law rate tau.', '1/s', 0.0, 1e5),
        S('smc.phi', 'SMC(sat) boundary layer, relative to sat_scale.', '-', 1e-6, 10.0),
        S('smc.sat_scale', 'Scale S of s for sat(s/(phi S)); 0 = c1 * force_scale.', 'N/s',
          0.0, 1e7),
        S('smc.force_scale', 'Force range for the default sat scale.', 'N', 0.1, 1e4),
        S('smc.transfer_time', 'Bumpless-transfer blend-out time.', 's', 1e-4, 10.0),
    ], 'afsmc': [
        S('afsmc.c1', 'AFSMC sliding-surface slope c1.', '1/s', 0.01, 1e4),
        S('afsmc.k', 'AFSMC switching gain k.', 'N/s^2', 0.0, 1e8),
        S('afsmc.tau', 'AFSMC exponential reaching-law rate tau.', '1/s', 0.0, 1e5),
        S('afsmc.switching', 'AFSMC switching function.', choices=('sat', 'sgn')),
        S('afsmc.phi', 'AFSMC boundary layer, relative to sat_scale.', '-', 1e-6, 10.0),
        S('afsmc.sat_scale', 'Scale S of s; 0 = c1 * force_scale.', 'N/s', 0.0, 1e7),
        S('afsmc.force_scale', 'Force range for the default sat scale.', 'N', 0.1, 1e4),
        S('afsmc.r1', 'Adaptation gain of theta_f.', '1/s^2', 0.0, 1e10),
        S('afsmc.r2', 'Adaptation gain of theta_g.', '1/(s^2 V^2)', 0.0, 1e10),
        S('afsmc.g_min', 'Projection floor of every theta_g element (keeps g_hat > 0).',
          'N/(s^2 V)', 1e-9, 1e9),
        S('afsmc.dead_zone', 'No adaptation while |s| <= dead_zone.', 'N/s', 0.0, 1e7),
        S('afsmc.adapt_limit', 'No adaptation while |s| > adapt_limit (the reaching '
          'phase of a large step; inf: always adapt).', 'N/s', 0.0, inf, allow_inf=True),
        S('afsmc.sigma', 'Sigma-modification leak towards the initial parameters (0: none, '
          "the paper's law; without it g_hat drifts down on long holds until the loop "
          'oscillates).', '1/s', 0.0, 1e4),
        S('afsmc.theta_f_bound', 'Box bound |theta_f - theta_f0| (inf: none).',
          'N/s^2', 0.0, inf, allow_inf=True),
        S('afsmc.inputs', "Fuzzy inputs: 'state' (x, dx/dt) or 'error' (e, de/dt).",
          choices=('state', 'error')),
        S('afsmc.centres_1', 'Membership centres of input 1.', 'N', 1),
        S('afsmc.widths_1', 'Gaussian widths of input 1 (one or one per centre).', 'N', 1),
        S('afsmc.centres_2', 'Membership centres of input 2.', 'N/s', 1),
        S('afsmc.widths_2', 'Gaussian widths of input 2.', 'N/s', 1),
        S('afsmc.operating_point', 'Force at which f_nom is evaluated for error inputs.', 'N',
          0.0, 1e4),
        S('afsmc.separate_g', 'Separate g estimates for intake and exhaust.'),
        S('afsmc.freeze_when_limited', 'Stop adapting while the command is clipped.'),
        S('afsmc.transfer_time', 'Bumpless-transfer blend-out time.', 's', 1e-4, 10.0),
        S('afsmc.observer_bandwidth', 'AFSMC disturbance observer: an ESO on the force '
          "estimating the fuzzy model's residual d = x'' - f_hat - g_hat u, added to the "
          'equivalent control (three poles at -observer_bandwidth; 0: off).', 'rad/s', 0.0, 1e5),
        S('afsmc.observer_restart', 'AFSMC disturbance observer: while |s| exceeds '
          'observer_restart * adapt_limit (the reaching phase of a step), restart it from the '
          'measurement (z3 = 0) at every update, so it enters the adaptation region without the '
          'rise in its estimate; a factor >= 1; inf: never.', '-', 1.0, inf, allow_inf=True),
        S('afsmc.composite_gain', 'AFSMC composite adaptation: the adaptive laws driven by '
          "s + composite_gain * z3 (the observer's prediction-error estimate) instead of s; "
          'acts only while observer_bandwidth > 0; 0: off.', 's', 0.0, 1.0),
        S('afsmc.adapt_effort_max', 'AFSMC: no adaptation while the applied effort exceeds '
          'this in magnitude (the valve open wide: near the force ceiling the force says more '
          'about the supply than about the rule base; inf: never).', 'V', 0.0, inf,
          allow_inf=True),
        S('afsmc.composite_effort_max', 'AFSMC composite adaptation: no composite term while '
          'the applied effort exceeds this (near the force ceiling; inf: never).', 'V', 0.0, inf,
          allow_inf=True),
        S('afsmc.command_filter', 'AFSMC first-order low-pass on the effort (the observer and '
          'the adaptation see the filtered effort; less valve movement under noise, less delay '
          'margin); 0: off.', 'rad/s', 0.0, 1e5),
        S('afsmc.delay_reference', 'AFSMC loop-delay schedule: with the measured sample-to-'
          'actuation delay D above this, the observer bandwidth is scaled by delay_reference/D '
          'and r1, r2 by its square (the delay margin: a loop with more delay tolerates less '
          'bandwidth); inf: off.', 's', 0.0, inf, allow_inf=True),
    ], 'adrc': [
        S('adrc.wc', 'ADRC controller bandwidth (kp = wc^2, kd = 2 wc).', 'rad/s', 0.1, 1e5),
        S('adrc.wo', 'ADRC observer bandwidth (three ESO poles at -wo).', 'rad/s', 0.1, 1e6),
        S('adrc.b0', 'ADRC fixed input gain for both ports (0: the nominal g_intake / '
          'g_exhaust).', 'N/(s^2 V)', 0.0, 1e12),
        S('adrc.b0_scale', 'ADRC factor on b0.', '-', 1e-3, 1e3),
        S('adrc.discretisation', "ADRC observer discretisation: 'zoh' (exact) or 'euler'.",
          choices=('zoh', 'euler')),
        S('adrc.transfer_time', 'ADRC take-over: 0 puts the offset into the disturbance '
          'estimate; > 0 blends it out over this time.', 's', 0.0, 10.0),
        S('adrc.command_filter', 'ADRC first-order low-pass on the effort inside the observer '
          'loop (the observer sees the filtered effort; cuts the noise its gains carry to the '
          'valve); 0: off.', 'rad/s', 0.0, 1e5),
    ], 'valve': [
        S('valve.neutral_voltage', 'Valve neutral voltage U0 (ports closed).', 'V', 0.0, 10.0),
        S('valve.band', 'Assumed half-width of the valve dead band (compensated).', 'V', 0.0, 5.0),
        S('valve.smoothing', 'Width of the smooth (tanh) dead-band compensation.', 'V', 1e-4, 5.0),
        S('valve.command_min', 'Lowest valve command.', 'V', 0.0, 10.0),
        S('valve.command_max', 'Highest valve command.', 'V', 0.0, 10.0),
    ], 'rate_filter': [
        S('rate_filter.kind', 'Force-rate estimator.', choices=('second_order', 'dirty')),
        S('rate_filter.cutoff_hz', 'Corner frequency of the force-rate estimator.', 'Hz',
          0.1, 2000.0),
        S('rate_filter.damping', 'Damping ratio of the second-order estimator.', '-', 0.05, 5.0),
    ], 'nominal': [
        S('nominal.a1', 'Nominal model x" = -a1 x - a2 dx/dt + g u + d: a1.', '1/s^2', -1e12, 1e12),
        S('nominal.a2', 'Nominal model: a2.', '1/s', -1e9, 1e9),
        S('nominal.d', 'Nominal model: drift d.', 'N/s^2', -1e12, 1e12),
        S('nominal.g_intake', 'Nominal input gain for intake (u >= 0).', 'N/(s^2 V)', 1e-9, 1e12),
        S('nominal.g_exhaust', 'Nominal input gain for exhaust (u < 0).', 'N/(s^2 V)', 1e-9, 1e12),
    ]}
    defaults = {k: (default_nominal() if k == 'nominal' else cls()) for k, cls in CONFIGS.items()}
    return {k: [s.with_default_from(defaults[k]) for s in specs] for k, specs in groups.items()}


def specs() -> list[ParamSpec]:
    """Every parameter of the node, in declaration order."""
    return [s for specs in groups().values() for s in specs]
