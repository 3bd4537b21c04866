"""The loop-trained ANFIS inverses of the hinf chains (errata A6: hinf-unscheduled; A7: the scheduled hinf)."""
import numpy as np
import pytest


@pytest.fixture(scope="module")
def short_params(params):
    return params.with_overrides({"simulation.duration_s": 2.0})


@pytest.fixture(scope="module")
def loop_data(short_params):
    from railmr_loop.anfis_loop import loop_training_data
    calls = []
    data = loop_training_data(short_params, seeds=(102,), progress=lambda k, n: calls.append((k, n)))
    assert calls == [(1, 1)]
    return data


def test_loop_data_are_the_vehicle_loop_excitation(loop_data):
    n = 2 * 2000                                     # two dampers x 2 s at 1 kHz
    assert loop_data.velocity_m_s.shape == (n,) and loop_data.inputs.shape == (n - 2, 5)
    assert np.all(np.isfinite(loop_data.force_n))
    assert 0.0 <= loop_data.current_a.min() and loop_data.current_a.max() <= 1.2 + 1e-12
    # far smaller piston motion than the paper's +-40 mm, 0-3 Hz data (the reason for A6)
    assert np.abs(loop_data.velocity_m_s).max() < 1.0
    assert abs(loop_data.n_train_rows - (n - 2) / 2) <= 2


def test_shipped_loop_model_inverts_the_loop_data_better_than_the_paper_model(loop_data):
    from railmr_damper.anfis import LOOP_MODEL_FILE, load_anfis
    loop, paper = load_anfis(LOOP_MODEL_FILE), load_anfis()
    hi = 1.2
    err = {}
    for name, model in (("loop", loop), ("paper", paper)):
        pred = np.clip(model(loop_data.inputs), 0.0, hi)
        err[name] = float(np.sqrt(np.mean((pred - loop_data.target_a) ** 2)))
    assert err["loop"] < 0.12, err                 # measured 0.080 A on the 10 s check record
    assert err["loop"] < err["paper"], err


@pytest.mark.parametrize("chain, model", [("hinf", "ENVELOPE_MODEL_FILE"), ("hinf-unscheduled", "LOOP_MODEL_FILE")])
def test_hinf_chains_use_their_models(params, chain, model):
    from railmr_damper import anfis
    from railmr_loop.chains import build_chain
    ch = build_chain(chain, params, kernels=False)
    want = anfis.load_anfis(getattr(anfis, model))
    np.testing.assert_array_equal(ch.damper_controller.anfis.consequents, want.consequents)
    assert ch.system_controller.demand_input == "damper_point_velocity"
    compiled = build_chain(chain, params)                    # the kernels carry the same model
    np.testing.assert_array_equal(compiled.damper_controller.anfis[7], want.consequents.T)


@pytest.fixture(scope="module")
def envelope_data(short_params):
    from railmr_loop.anfis_loop import envelope_training_data
    calls = []
    data = envelope_training_data(short_params, seeds=(103,), speeds_kmh=(200.0, 350.0),
                                  progress=lambda k, n: calls.append((k, n)))
    assert calls == [(1, 2), (2, 2)]
    return data


def test_envelope_data_are_the_scheduled_loop_at_each_speed_with_the_controllers_damper(short_params,
                                                                                      envelope_data):
    from railmr_damper.bouc_wen import simulate
    from railmr_loop.components import controller_damper_model
    n = 2 * 2 * 2000                                 # two speeds x two dampers x 2 s at 1 kHz
    d = envelope_data
    assert d.velocity_m_s.shape == (n,) and d.inputs.shape == (n - 2, 5)
    assert 0.0 <= d.current_a.min() and d.current_a.max() <= 1.2 + 1e-12
    # the force is the controller's damper model's (identified), not the plant's Table 2
    ident = controller_damper_model(short_params)
    np.testing.assert_allclose(d.force_n, simulate(ident, 1e-3, d.velocity_m_s, d.current_a), rtol=1e-12)
    table = simulate(short_params.damper, 1e-3, d.velocity_m_s, d.current_a)
    assert np.max(np.abs(table - d.force_n)) > 1.0
    # each speed's runs are its own: the 350 km/h half moves the pistons faster
    half = n // 2
    assert np.std(d.velocity_m_s[half:]) > np.std(d.velocity_m_s[:half])


def test_shipped_envelope_model_inverts_the_scheduled_loop_better_than_the_a6_model(envelope_data):
    """On a seed and speeds outside its training data (seed 103; trained on 101, checked on 102)."""
    from railmr_damper.anfis import ENVELOPE_MODEL_FILE, LOOP_MODEL_FILE, load_anfis
    err = {}
    for name, f in (("envelope", ENVELOPE_MODEL_FILE), ("loop", LOOP_MODEL_FILE)):
        pred = np.clip(load_anfis(f)(envelope_data.inputs), 0.0, 1.2)
        err[name] = float(np.sqrt(np.mean((pred - envelope_data.target_a) ** 2)))
    assert err["envelope"] < 0.97 * err["loop"], err          # measured 0.123 A against 0.132 A (AMD EPYC VM)


def test_shipped_envelope_model_says_what_it_was_trained_on(params):
    from railmr_damper.anfis import ENVELOPE_MODEL_FILE, load_anfis
    from railmr_loop.anfis_loop import envelope_trained_on, envelope_training_rates
    meta = load_anfis(ENVELOPE_MODEL_FILE).metadata
    assert meta["trained_on"] == envelope_trained_on(params.anfis.loop_seeds, params.controller.schedule_speeds_kmh,
                                                     envelope_training_rates(params))
    assert "[6.0, 12.0, 15.0, 15.0] A/s" in meta["trained_on"]     # the rates it was made with (see the constant)
    assert meta["n_train_rows"] == 79998          # two dampers x 10 s x four speeds of the first seed, and 2 rows


def test_demand_input_is_checked(params):
    from railmr_controller.semi_active import CurrentShapingController
    with pytest.raises(ValueError, match="demand_input"):
        CurrentShapingController(params.damper, params.velocity_estimator, 1e-3, demand_input="jerk")


def test_train_anfis_command_with_the_envelope_excitation(tmp_path, params):
    """``railmr damper train-anfis --excitation envelope`` (2 epochs: the wiring; the shipped model's 300 take ~2 min):
    a model of the same network, its metadata saying what it was trained on, its metrics."""
    import json
    import subprocess
    import sys

    from railmr_damper.anfis import ENVELOPE_MODEL_FILE, load_anfis
    from railmr_loop.anfis_loop import envelope_trained_on, envelope_training_rates
    out, js = tmp_path / "env.npz", tmp_path / "env.json"
    r = subprocess.run([sys.executable, "-m", "railmr_bringup.cli", "damper", "train-anfis", "--excitation", "envelope",
                        "--epochs", "2", "--out", str(out), "--json", str(js)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    new, shipped = load_anfis(out), load_anfis(ENVELOPE_MODEL_FILE)
    assert new.consequents.shape == shipped.consequents.shape
    assert new.metadata["trained_on"] == envelope_trained_on(params.anfis.loop_seeds,
                                                            params.controller.schedule_speeds_kmh,
                                                            envelope_training_rates(params))
    assert new.metadata["n_train_rows"] == shipped.metadata["n_train_rows"]
    m = json.loads(js.read_text())
    assert m["epochs"] == 2 and 0.0 < m["check_current_rmse_a"] < 0.5
