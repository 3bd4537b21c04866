"""The grid of a sweep: speeds, cells, tasks, passive pairs, truth vs design, checks before any task."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from sweep_support import mini_plan

from railmr_bringup.sweep.executor import task_key
from railmr_bringup.sweep.plan import SweepError, cell_params, parse_controllers, parse_speeds
from railmr_loop.variations import VariationError
from railmr_plant.measured_track import MeasuredTrackError, write_track_csv


def test_parse_speeds():
    assert parse_speeds("200:350:25") == (200, 225, 250, 275, 300, 325, 350)
    assert parse_speeds("200:340:25") == (200, 225, 250, 275, 300, 325)
    assert parse_speeds("0.1:0.3:0.1") == (0.1, 0.2, 0.3)
    assert parse_speeds("300") == (300.0,) and parse_speeds(" 250, 300 ") == (250.0, 300.0)
    for bad in ("200:350", "350:200:25", "200:350:0", "fast", "0,100", "250,250", ""):
        with pytest.raises(SweepError, match="--speeds"):
            parse_speeds(bad)
    with pytest.raises(Exception, match="unknown controller chain 'hinff'"):
        parse_controllers("passive,hinff")


def test_cells_tasks_and_shared_passive_runs():
    plan = mini_plan(controllers=("hinf",), seeds=(1, 2, 3, 4, 5), seeds_per_task=2,
                     varies=(("damper.force_scale", (0.85, 1)), ("vehicle.m_c_scale", (1, 1.2))))
    assert len(plan.assignments) == 4
    # passive is added (hinf's baseline); one passive run per distinct truth: force_scale leaves the plant alone
    passive = [t for t in plan.tasks if t["controller"] == "passive"]
    hinf = [t for t in plan.tasks if t["controller"] == "hinf"]
    assert len(passive) == 2 * 2 * 3 and len(hinf) == 2 * 4 * 3           # speeds x truths|variations x chunks
    assert [t["seeds"] for t in hinf[:3]] == [[1, 2], [3, 4], [5]]
    assert {t["labels"]["damper.force_scale"] for t in passive} == {None}
    assert {t["labels"]["vehicle.m_c_scale"] for t in passive} == {1.0, 1.2}
    assert plan.n_runs == 2 * 2 * 5 + 2 * 4 * 5
    assert len(plan.cells) == 2 * 4 * 2 and len({task_key(t) for t in plan.tasks}) == len(plan.tasks)
    for cell in plan.cells:           # each controlled cell is paired with a passive task of its truth
        assert any(t["controller"] == "passive" and t["truth_key"] == cell.truth_key
                   and t["speed_kmh"] == cell.speed_kmh for t in passive)
    keys = {c.truth_key for c in plan.cells if c.controller == "passive" and c.speed_kmh == 300}
    assert len(keys) == 2
    noisy = mini_plan(controllers=("hinf",), speeds=(300.0,), varies=(("sensors.noise_m_s2", (0.0, 0.02)),))
    assert [t["controller"] for t in noisy.tasks] == ["passive", "hinf", "hinf"]   # the passive vehicle has no sensors


def test_truth_design_and_speed():
    plan = mini_plan(controllers=("hinf",), speeds=(250.0,), varies=(("damper.force_scale", (1.15,)),))
    base = plan.base
    truth, design = cell_params(base, 250.0, {"damper.force_scale": 1.15}, ())
    assert truth.simulation.speed_kmh == design.simulation.speed_kmh == 250.0     # the controller knows the speed
    assert truth.damper.c1_n_s_per_mm == pytest.approx(1.15 * base.damper.c1_n_s_per_mm, rel=1e-15)
    assert design.damper == base.damper                                            # designed for the nominal damper
    t2, d2 = cell_params(base, 250.0, {"damper.force_scale": 1.15}, ("damper.force_scale",))
    assert t2 == truth and d2.damper == truth.damper
    plan2 = mini_plan(controllers=("hinf",), varies=(("damper.force_scale", (1.15,)),),
                      design_keys=("damper.force_scale",))
    assert {task_key(t) for t in plan2.tasks} != {task_key(t) for t in plan.tasks}


def test_checks_before_any_task(tmp_path):
    with pytest.raises(VariationError, match="use --speeds"):
        mini_plan(varies=(("simulation.speed_kmh", (200, 300)),))
    with pytest.raises(VariationError, match="--vary-design damper.c1_n_s_per_mm: not a varied key"):
        mini_plan(varies=(("damper.force_scale", (1, 2)),), design_keys=("damper.c1_n_s_per_mm",))
    with pytest.raises(VariationError, match="already changes the design"):
        mini_plan(varies=(("controller.semi_yaw_priority", (1, 2)),), design_keys=("controller.semi_yaw_priority",))
    with pytest.raises(VariationError, match="unknown key"):
        mini_plan(varies=(("vehicle.mass", (1, 2)),))
    with pytest.raises(VariationError, match="must be > 0"):
        mini_plan(varies=(("vehicle.m_c_scale", (1, 0)),))
    # a measured track too short for the run is found when planning (the plant's own check)
    s = np.arange(0, 200.0, 0.25)
    short = write_track_csv(tmp_path / "short.csv", s, 1e-3 * np.sin(s), 1e-4 * np.cos(s))
    with pytest.raises(MeasuredTrackError, match="too short"):
        mini_plan(overrides={"track.spectrum": "measured", "track.measured_file": str(short),
                             "simulation.warmup_s": 1.0})


def test_a_task_runs_its_seeds_together_and_each_row_is_its_own_run():
    """The runner batches a task's seeds on the kernel (run_many): each row equals the seed run alone to
    rounding (1e-9); above the hunting speed every seed of the task is its own 'diverged' row."""
    from sweep_support import assert_equal_runs, serial_reference

    from railmr_bringup.sweep.runner import run_task
    plan = mini_plan(controllers=("hinf",), speeds=(300.0, 600.0), seeds=(1, 2, 3), duration=5.0, seeds_per_task=3)
    tasks = [t for t in plan.tasks if t["controller"] == "hinf"]
    rows = {t["speed_kmh"]: run_task(t) for t in tasks}
    ok, bad = pd.DataFrame(rows[300.0]), pd.DataFrame(rows[600.0])
    assert list(ok["seed"]) == [1, 2, 3] and (ok["status"] == "ok").all()
    assert ok["build_s"].iloc[1:].eq(0.0).all() and (ok["wall_s"] > 0).all()
    want = serial_reference(mini_plan(controllers=("hinf",), speeds=(300.0,), seeds=(1, 2, 3), duration=5.0,
                                      seeds_per_task=3))
    assert_equal_runs(ok, want[want.controller == "hinf"], rtol=1e-9)
    assert list(bad["seed"]) == [1, 2, 3] and (bad["status"] == "diverged").all()
    assert bad["message"].str.contains("600 km/h").all() and bad["rms_yc"].isna().all()
