"""The closed-loop plant's track forcing is computed a block at a time (plant.Plant._forcing_row):
for a long run the whole array was ~1 GB, built inside the first step, and the plant could not
answer a stop signal meanwhile (seen: a 3600 s lock-step run ignored SIGINT and SIGTERM)."""
import dataclasses

import numpy as np


def _plant(seconds):
    from railmr_msgs_py.params import load_params_file
    from railmr_plant.parameters import plant_params_from_mapping
    from railmr_plant.plant import Plant
    pp = plant_params_from_mapping(load_params_file())
    pp = dataclasses.replace(pp, simulation=dataclasses.replace(pp.simulation, duration_s=seconds, warmup_s=0.5))
    return Plant(pp, semi_active=True, seed=5)


def test_block_rows_equal_the_whole_run_forcing(monkeypatch):
    from railmr_plant.plant import Plant
    monkeypatch.setattr(Plant, "FORCING_BLOCK", 997)          # several blocks, a ragged last one
    pl = _plant(3.0)
    full = pl.discrete.track_forcing(pl.track.w)
    for r in (0, 1, 996, 997, 998, 1993, 1994, full.shape[0] - 1, 5, 2500):   # back and forth
        np.testing.assert_array_equal(pl._forcing_row(r), full[r])
    assert pl._forcing_cache[1].shape[0] <= 997


def test_blocked_closed_loop_run_is_bit_identical(monkeypatch):
    """The same forces in, the same states out, whatever the block size."""
    from railmr_plant.plant import Plant

    def states(block):
        monkeypatch.setattr(Plant, "FORCING_BLOCK", block)
        pl = _plant(1.0)
        rng = np.random.default_rng(2)
        out = []
        while not pl.finished:
            pl.step(rng.normal(0.0, 1e3, 2))
            out.append(pl.state.copy())
        return np.array(out)
    np.testing.assert_array_equal(states(65536), states(313))
