import tempfile

import jax
import pytest

from physics.robots import get

# One XLA compilation cache for the session: every BatchedEnv and train() jits the same pure
# functions again (new partials, so a new jit cache), and the cache turns those into loads.
jax.config.update("jax_compilation_cache_dir", tempfile.mkdtemp(prefix="legcodesign-jax-"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


@pytest.fixture(scope="session")
def lite3():
    cfg = get("lite3")
    return cfg, cfg.load()
