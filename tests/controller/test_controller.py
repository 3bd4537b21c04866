"""The discrete SystemController: eq (30) split, eq (37) mapping, sign convention, discretisation."""
import numpy as np
import pytest

from railmr_controller.discrete import discretise
from railmr_controller.hinf_controller import HinfSystemController, eq37_matrix
from railmr_controller.synthesis import StateSpaceController


def _static(gain, dt=1e-3):
    return StateSpaceController(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[gain]]), dt)


def test_eq37_mapping_and_damper_convention():
    """With static K_Y = kY, K_L = kL: u1 = (α kL yL + β kY yY)/2, u2 = (α kL yL - β kY yY)/2,
    y_Y = (a1 - a2)/2, y_L = (a1 + a2)/2 (eq 30), returned as F = -u."""
    kY, kL, alpha, beta = 3.0, 5.0, 8.0, 1.0
    c = HinfSystemController(_static(kY), _static(kL), alpha, beta)
    a1, a2 = 0.7, -0.2
    yY, yL = (a1 - a2) / 2, (a1 + a2) / 2
    uY, uL = kY * yY, kL * yL
    u1, u2 = (alpha * uL + beta * uY) / 2, (alpha * uL - beta * uY) / 2
    F = c.step(np.array([a1, a2, 9.0, -9.0]))          # bogie accelerometers are not used
    assert F == pytest.approx([-u1, -u2])
    assert eq37_matrix(alpha, beta) @ [uY, uL] == pytest.approx([u1, u2])


def test_sign_positive_lateral_acceleration_gives_positive_damper_force(design):
    """A car body accelerating +y (a1 = a2 > 0) gains +y velocity; the controller acts like a
    skyhook damper, u = -c v on the car body, i.e. damper-convention F > 0 at both dampers,
    equal (no yaw). A +yaw acceleration (a1 = -a2 > 0) gives F1 > 0 > F2."""
    c = design.system_controller()
    for _ in range(100):                                   # 100 ms of +0.1 m/s^2
        F = c.step(np.array([0.1, 0.1, 0.0, 0.0]))
    assert F[0] > 0 and F[1] > 0 and F[0] == pytest.approx(F[1], rel=1e-9)
    c.reset()
    for _ in range(100):
        F = c.step(np.array([0.1, -0.1, 0.0, 0.0]))
    assert F[0] > 0 > F[1] and F[0] == pytest.approx(-F[1], rel=1e-9)


def test_reset_restores_the_initial_state(design):
    c = design.system_controller()
    a = np.array([0.3, -0.1, 0.0, 0.0])
    first = [c.step(a).copy() for _ in range(5)]
    c.reset()
    again = [c.step(a).copy() for _ in range(5)]
    assert np.allclose(first, again)


@pytest.mark.parametrize("method", ["tustin", "zoh"])
@pytest.mark.parametrize("loop", ["yaw", "lateral"])
def test_discrete_matches_continuous_at_low_frequency(design, loop, method):
    K = design.continuous[loop]
    Kd = discretise(K, design.dt, method)
    w = 2 * np.pi * np.array([0.1, 0.5, 1.0, 2.0, 5.0])
    hc, hd = K.freqresp(w), Kd.freqresp(w)
    assert np.allclose(hd, hc, rtol=0.03)
    assert np.max(np.abs(np.linalg.eigvals(Kd.A))) < 1.0       # stays stable


def test_tustin_is_exact_at_dc_and_prewarp_is_exact_at_its_frequency():
    K = StateSpaceController(np.array([[-30.0]]), np.array([[1.0]]), np.array([[30.0]]), np.array([[0.0]]))
    Kd = discretise(K, 1e-3, "tustin")
    assert Kd.freqresp([1e-6])[0] == pytest.approx(1.0, rel=1e-6)
    Kp = discretise(K, 1e-3, "tustin", prewarp_hz=100.0)
    w = 2 * np.pi * 100.0
    assert Kp.freqresp([w])[0] == pytest.approx(K.freqresp([w])[0], rel=1e-9)


def test_step_output_is_a_fresh_array(design):
    c = design.system_controller()
    F1 = c.step(np.array([0.1, 0.1, 0, 0]))
    F2 = c.step(np.array([0.1, 0.1, 0, 0]))
    assert F1 is not F2 and F1.shape == (2,)
