"""Shared test helpers: the bundled configs and their models."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from pathlib import Path

import pytest

from ccgmpc.design.model import Model, build_model
from ccgmpc.design.spec import load_spec

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@cache
def _model(name: str) -> Model:
    return build_model(load_spec(CONFIGS / f"{name}.yaml"))


@pytest.fixture(scope="session")
def configs() -> Path:
    """The directory of the bundled specs."""
    return CONFIGS


@pytest.fixture(scope="session")
def cache_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The robust build of configs/phantom4pro.yaml, made once per test session."""
    from ccgmpc.offline.pipeline import build

    return build(CONFIGS / "phantom4pro.yaml", "robust", tmp_path_factory.mktemp("cache")).path


@pytest.fixture(scope="session")
def built(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str, str], Path]:
    """``built("crazyflie", "thesis")``: the build of a bundled spec in a mode, made once per
    session and shared by the tests that fly it."""
    from ccgmpc.offline.pipeline import build

    root = tmp_path_factory.mktemp("builds")

    @cache
    def get(name: str, mode: str) -> Path:
        return build(CONFIGS / f"{name}.yaml", mode, root).path  # type: ignore[arg-type]

    return get


@pytest.fixture(scope="session")
def model_of() -> Callable[[str], Model]:
    """``model_of("phantom4pro")``: the (immutable, cached) model of a bundled spec."""
    return _model
