import pytest

from physics.robots import get


@pytest.fixture(scope="session")
def lite3():
    cfg = get("lite3")
    return cfg, cfg.load()
