"""Shared fixtures for the model tests."""

from __future__ import annotations

import pytest

from tdct_model import TDCTModel, load_params


@pytest.fixture(scope="session")
def params():
    return load_params()


@pytest.fixture(scope="session")
def model(params):
    return TDCTModel(params)


@pytest.fixture(scope="session")
def model_no_gravity(params):
    return TDCTModel(params.replace(gravity=(0.0, 0.0, 0.0)))
