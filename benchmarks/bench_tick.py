"""Cost of plant_sim's tick on the plant core: step then sample against step then measure.

``sample`` reads the sensors at the tick (plant_sim since 2026-12-15), ``measure`` returns the
sample of the last sensor instant (before); both in one run, alternated.

20 000 ticks of jittered length (1 ms +- 0.3 ms RMS), numba backend, dt_sim 0.1 ms (plant_sim's
default), at 40 N; prints microseconds per tick and the ratio::

    python benchmarks/bench_tick.py [--ticks 20000] [--repeats 3]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from flap_force_sim.plant import PlantParams, PneumaticPlant


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--ticks', type=int, default=20000)
    ap.add_argument('--repeats', type=int, default=3)
    args = ap.parse_args(argv)
    plant = PneumaticPlant(PlantParams(), seed=0, dt_sim=1e-4, backend='numba')
    plant.reset(force=40.0)
    h = np.clip(1e-3 + 3e-4 * np.random.default_rng(0).standard_normal(args.ticks), 1e-4, None)
    best = {'measure': np.inf, 'sample': np.inf}
    for _ in range(args.repeats):
        for name in best:
            read = getattr(plant, name)
            t = time.perf_counter()
            for x in h:
                plant.step(5.3, x)
                read()
            best[name] = min(best[name], (time.perf_counter() - t) / h.size)
    for name, s in best.items():
        print(f'step + {name}: {s * 1e6:.2f} us per tick (best of {args.repeats})')
    print(f'ratio sample / measure: {best["sample"] / best["measure"]:.2f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
