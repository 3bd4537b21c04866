"""The semi-active H-infinity re-synthesis of the ``hinf`` chain (errata H13-H16)."""
import numpy as np
import pytest


@pytest.fixture(scope="module")
def semi_design(plant_params, cparams):
    from railmr_controller.design import design_hinf
    return design_hinf(plant_params.vehicle, cparams, plant_params.simulation.control_period_s, "semi-active")


def test_damper_point_velocity_is_measured_and_weighted(plant_params, cparams):
    from railmr_controller.generalized_plant import build_generalized_plants
    P = build_generalized_plants(plant_params.vehicle, cparams, variant="semi-active")
    lat = P["lateral"].model
    np.testing.assert_allclose(lat.Cm, [1.0, 0.0, -plant_params.vehicle.h2, 0.0])
    np.testing.assert_allclose(lat.Cp, lat.Cm)
    assert lat.Dm1 == lat.Dm2 == lat.Dp1 == lat.Dp2 == 0.0
    np.testing.assert_allclose(P["yaw"].model.Cm, [1.0, 0.0])
    # C2y per loop (H14): the yaw model on the semi-active plant, the rolling pendulum with Table A1's C2y
    assert cparams.semi_yaw_design_c2y == "zero" and cparams.semi_lateral_design_c2y == "table"
    assert P["yaw"].model.A[0, 0] == 0.0
    np.testing.assert_allclose(lat.A[0, 0], -2 * plant_params.vehicle.c2y / plant_params.vehicle.m_c)


@pytest.mark.parametrize("loop", ["yaw", "lateral"])
def test_semi_active_design_verified_and_stable(semi_design, loop):
    r = semi_design.report[loop]
    assert r["closed_loop_stable"] and np.isfinite(r["gamma"])
    assert r["verified_norm"] <= r["gamma"] * 1.02
    assert np.all(semi_design.continuous[loop].poles().real < 0)
    assert np.all(np.abs(np.linalg.eigvals(semi_design.discrete[loop].A)) < 1)


@pytest.mark.parametrize("loop", ["yaw", "lateral"])
def test_semi_active_design_is_damper_like_at_the_body_modes(semi_design, loop):
    """u = K v with K near 180 deg: force against the car-body velocity (what a semi-active damper
    can give); measured yaw 171-177, lateral 154-178 deg over 0.1-2.5 Hz (docs/controller.md)."""
    f = np.array([0.1, 0.3, 0.6, 1.0, 1.5, 2.5])
    ph = np.degrees(np.angle(semi_design.continuous[loop].freqresp(2 * np.pi * f))) % 360.0
    assert np.all((ph > 140.0) & (ph < 220.0)), ph
