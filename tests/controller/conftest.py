"""Shared fixtures: the shipped parameters and one synthesised design per session."""
import pytest


@pytest.fixture(scope="session")
def mapping():
    from railmr_msgs_py.params import load_params_file
    return load_params_file()


@pytest.fixture(scope="session")
def plant_params(mapping):
    from railmr_plant.parameters import plant_params_from_mapping
    return plant_params_from_mapping(mapping)


@pytest.fixture(scope="session")
def cparams(mapping):
    from railmr_controller.parameters import controller_params_from_mapping
    return controller_params_from_mapping(mapping)


@pytest.fixture(scope="session")
def design(plant_params, cparams):
    from railmr_controller.design import design_hinf
    return design_hinf(plant_params.vehicle, cparams, plant_params.simulation.control_period_s, "paper")
