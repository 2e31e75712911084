"""Polishing path geometry: kept under this name, defined in :mod:`flap_force_common.path`.

The path's geometry is shared by the setpoint generator (the force along it) and the simulator
(``plant_sim``'s contact patch along it), and the simulator must not import the control package:
the module lives in ``flap_force_common``. Everything public is re-exported here.
"""
from flap_force_common.path import (  # noqa: F401
    MAX_PATH_BYTES,
    MM,
    MM_PER_MIN,
    PathFileError,
    PolishPath,
    ProgressTracker,
)

__all__ = ['MAX_PATH_BYTES', 'PathFileError', 'PolishPath', 'ProgressTracker', 'MM',
           'MM_PER_MIN']
