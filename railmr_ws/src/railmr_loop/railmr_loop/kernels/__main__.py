"""``python -m railmr_loop.kernels``: compile (or load) every kernel once and say how long it took.

``make venv`` runs it after installing, so the first ``railmr sim`` or node start of a machine does
not pay the compilation (numba caches the machine code next to the modules); a cold start prints
its compile time here.
"""
from __future__ import annotations

import sys
import time

from ..chains import build_chain
from ..engine import run
from ..fault_tolerance import monitored
from ..params import load_params
from .components import warm_up


def main() -> int:
    t0 = time.perf_counter()
    params = load_params(overrides={"simulation.duration_s": 0.01, "simulation.warmup_s": 0.0})
    for name in ("hinf", "hinf-ideal-inverse", "observer-skyhook"):
        chain = build_chain(name, params)
        warm_up(chain)
        run(params.plant, chain, seed=1)
        monitored(chain, params)                # the sensor monitor's kernels (and its detection observer's)
    print(f"railmr: compiled kernels ready ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
