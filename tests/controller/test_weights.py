"""Both readings of the weights of eqs (32)-(33), (35)-(36)."""
import numpy as np
import pytest

from railmr_controller.weights import make_weight


def test_printed_acceleration_weight_is_a_notch(cparams):
    W = make_weight(cparams.yaw_acc_weight, "printed")
    assert abs(W(0j)) == pytest.approx(1.0)
    assert abs(W(5j)) == pytest.approx(1.17 / 15.54, rel=1e-6)      # minimum at 0.8 Hz
    assert abs(W(1e5j)) == pytest.approx(1.0, rel=1e-3)


def test_inverted_acceleration_weight_peaks_at_the_body_mode(cparams):
    W = make_weight(cparams.lateral_acc_weight, "inverted")
    w = np.logspace(-2, 3, 2000)
    mag = np.abs(W(1j * w))
    assert w[np.argmax(mag)] == pytest.approx(np.sqrt(23.0), rel=0.02)
    assert mag.max() == pytest.approx(15.54 / 2.77, rel=1e-3)


@pytest.mark.parametrize("reading,dc,hf", [("printed", 1.0, 1 / 20), ("inverted", 1.0, 20.0)])
def test_force_weight_readings(cparams, reading, dc, hf):
    W = make_weight(cparams.yaw_force_weight, reading)
    g = cparams.yaw_force_weight.gain
    assert abs(W(0j)) == pytest.approx(g * dc)
    assert abs(W(1e7j)) == pytest.approx(g * hf, rel=1e-3)


def test_state_space_matches_transfer_function(cparams):
    W = make_weight(cparams.yaw_force_weight, "inverted")
    for w in (0.3, 30.0, 3000.0):
        s = 1j * w
        ss = (W.C @ np.linalg.solve(s * np.eye(W.order) - W.A, W.B) + W.D)[0, 0]
        assert ss == pytest.approx(W(s), rel=1e-9)
