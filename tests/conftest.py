import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_enable_concurrency_optimized_scheduler=false")

import pytest  # noqa: E402

from physics.robots import get  # noqa: E402


@pytest.fixture(scope="session")
def lite3():
    cfg = get("lite3")
    return cfg, cfg.load()
