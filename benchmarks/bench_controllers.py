"""Per-update cost of the four control laws (scalar mode and batch mode), and of one closed loop.

Run: python benchmarks/bench_controllers.py   (prints a Markdown table; append it to
BENCHMARKS.md under "## Controllers"). Timing is wall clock on the machine at hand.
"""

from __future__ import annotations

import platform
import time

import numpy as np

from flap_force_control.controllers import CONTROLLER_NAMES, make_controller
from flap_force_control.harness import STEP, nominal_model, run_controller
from flap_force_control.tools.reproduce_paper import DEADBAND, GAINS, RATE_FILTER


def _inputs(n_steps: int, n: int | None):
    rng = np.random.default_rng(0)
    shape = (n_steps,) if n is None else (n_steps, n)
    x = 60.0 + rng.normal(0.0, 1.0, shape)
    dx = rng.normal(0.0, 100.0, shape)
    return x, dx


def per_update(name: str, n: int | None, n_steps: int = 20000, repeats: int = 3, config=None,
               **kw) -> float:
    """Best-of-``repeats`` mean cost of one ``update`` [s] (whole batch for ``n``).

    ``config``: the law's configuration (default its :data:`GAINS` row); ``kw`` go to the
    controller's class (e.g. ``backend="numpy"`` for the AFSMC).
    """
    config = GAINS[name] if config is None else config
    if kw:
        cls = type(make_controller(name, config, nominal_model(), batch=2))
        ctrl = cls(config, nominal_model(), deadband=DEADBAND, batch=n, **kw)
    else:
        ctrl = make_controller(name, config, nominal_model(), deadband=DEADBAND, batch=n)
    x, dx = _inputs(n_steps, n)
    if n is None:
        x, dx = x.tolist(), dx.tolist()
    best = np.inf
    for _ in range(repeats):
        ctrl.reset()
        t0 = time.perf_counter()
        for k in range(n_steps):
            ctrl.update(x[k], dx[k], 60.0, 0.0, 0.0, 1e-3)
        best = min(best, (time.perf_counter() - t0) / n_steps)
    return best


def main() -> None:
    print(f'Python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}')
    print()
    print('| law | scalar update [us] | batch of 200: per update [us] | per plant [us] |')
    print('| --- | --- | --- | --- |')
    for name in CONTROLLER_NAMES:
        s = per_update(name, None)
        b = per_update(name, 200, n_steps=2000)
        extra = ''
        if name == 'afsmc':
            backend = getattr(
                make_controller(name, GAINS[name], nominal_model()), 'backend', 'numpy'
            )
            extra = f' (25 rules, the default: observer 25 rad/s; scalar: {backend})'
        print(f'| {name}{extra} | {1e6 * s:.1f} | {1e6 * b:.1f} | {1e6 * b / 200:.2f} |')
    paper = GAINS['afsmc'].replace(observer_bandwidth=0.0, k=3.9e3)  # composite: inert
    s = per_update('afsmc', None, config=paper)
    b = per_update('afsmc', 200, n_steps=2000, config=paper)
    print(f"| afsmc, the paper's law (no observer, k 3.9e3) | {1e6 * s:.1f} | "
          f'{1e6 * b:.1f} | {1e6 * b / 200:.2f} |')
    try:
        s = per_update('afsmc', None, backend='numpy')
    except TypeError:  # a controller without backends
        pass
    else:
        print(f'| afsmc, scalar numpy fallback (no numba) | {1e6 * s:.1f} | - | - |')
    print()
    print(
        '| closed loop, 1 s step at 1 kHz (plant RK4 at 50 us + controller + rate filter)'
        ' | wall [s] |'
    )
    print('| --- | --- |')
    exp = STEP.replace(duration=1.0)
    run_controller(
        'pid', GAINS['pid'], None, exp.replace(duration=0.05)
    )  # warm-up (imports, kernels)
    for name in ('pid', 'afsmc'):
        t0 = time.perf_counter()
        run_controller(name, GAINS[name], None, exp, deadband=DEADBAND, rate_filter=RATE_FILTER)
        print(f'| {name}, one plant | {time.perf_counter() - t0:.2f} |')
    from flap_force_sim.params import PlantParams

    t0 = time.perf_counter()
    run_controller(
        'afsmc',
        GAINS['afsmc'],
        [PlantParams()] * 50,
        exp,
        deadband=DEADBAND,
        rate_filter=RATE_FILTER,
    )
    dt = time.perf_counter() - t0
    print(f'| afsmc, batch of 50 plants | {dt:.2f} ({dt / 50:.3f} per plant) |')


if __name__ == '__main__':
    main()
