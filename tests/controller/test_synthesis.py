"""H-infinity synthesis (eqs 31-37): gamma finite, independent norm check, clear failures."""
import time

import numpy as np
import pytest

from railmr_controller.generalized_plant import build_generalized_plants, lateral_model, yaw_model
from railmr_controller.synthesis import SynthesisError, synthesize
from railmr_controller.verify import closed_loop, hinf_norm, verify
from railmr_msgs_py.errors import is_user_error


@pytest.mark.parametrize("loop", ["yaw", "lateral"])
def test_synthesis_gamma_finite_and_verified(design, loop):
    r = design.report[loop]
    assert np.isfinite(r["gamma"]) and 0 < r["gamma"] < 1e3
    assert r["closed_loop_stable"]
    assert r["verified_norm"] <= r["gamma"] * 1.02
    # the gamma found is (close to) optimal: the norm is not far below it
    assert r["verified_norm"] >= 0.8 * r["gamma_opt"]
    assert r["order"] == design.continuous[loop].order == r["plant_order"]


def test_verify_detects_a_wrong_controller(design, plant_params, cparams):
    """The check is real: a controller with its sign flipped fails it."""
    from railmr_controller.synthesis import synthesize_loops
    L = synthesize_loops(plant_params.vehicle, cparams)["lateral"]
    good = verify(L)
    assert good.ok
    bad = hinf_norm(closed_loop(L.plant, L.K, gain=-1.0))[0]
    assert not bad <= good.gamma * 1.02


def test_ill_posed_plant_times_out_with_clear_error(plant_params, cparams):
    """Regularising noise 1e-9 makes SB10AD loop for minutes: we kill it at the bound."""
    P = build_generalized_plants(plant_params.vehicle, cparams.with_(
        sensor_noise_m_s2=1e-9, design_c2y="table", weight_reading="printed", force_scale_n=1.0))["yaw"]
    t0 = time.perf_counter()
    with pytest.raises(SynthesisError, match=r"yaw loop did not finish within 3 s") as exc:
        synthesize(P, gamma_max=1e100, timeout_s=3.0)
    assert time.perf_counter() - t0 < 20
    assert is_user_error(exc.value)


def test_unregularised_plant_names_the_loop_and_cause(plant_params, cparams):
    P = build_generalized_plants(plant_params.vehicle, cparams.with_(sensor_noise_m_s2=1e-300,
                                                                     design_c2y="table"))["lateral"]
    with pytest.raises(SynthesisError, match=r"lateral loop.*(full row rank|sensor noise)"):
        synthesize(P, timeout_s=20)


def test_no_controller_below_gamma_max(plant_params, cparams):
    P = build_generalized_plants(plant_params.vehicle, cparams)["yaw"]
    with pytest.raises(SynthesisError, match=r"yaw loop.*gamma_max"):
        synthesize(P, gamma_max=0.5, gamma_min=0.1, timeout_s=20)


def test_design_models_corrections(plant_params, cparams):
    v = plant_params.vehicle
    # eq (34) printed row 3 has an unstable eigenvalue; corrected is stable (with C2y)
    printed = lateral_model(v, cparams.with_(lateral_a_row3="as_printed", design_c2y="table"))
    corrected = lateral_model(v, cparams.with_(design_c2y="table"))
    assert np.max(np.linalg.eigvals(printed.A).real) > 0
    assert np.max(np.linalg.eigvals(corrected.A).real) < 0
    # the yaw model's natural frequency is the ~0.8 Hz the weights centre on (eq 32)
    y = yaw_model(v, cparams)
    f = np.abs(np.linalg.eigvals(y.A)) / 2 / np.pi
    assert np.allclose(f, 0.8, atol=0.02)
    # eq (31) third line: the measurement has its own feedthrough D22 = l^2/J_cz
    assert y.Dm2 == pytest.approx(v.l ** 2 / v.j_cz)
    # z_L reading: the acceleration row equals the measurement; the velocity reading does not
    vel = lateral_model(v, cparams.with_(lateral_performance="velocity"))
    assert np.allclose(corrected.Cp, corrected.Cm) and not np.allclose(vel.Cp, vel.Cm)
