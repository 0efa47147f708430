import os

import tempfile

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
# Many tests (and the CLI runs they start as subprocesses) compile the same world generators
# and training chunks; XLA's persistent cache compiles each once per machine. It changes no
# result: a cache entry is keyed by the program, the jax version and the backend.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      os.path.join(tempfile.gettempdir(), "ctsac-jax-test-xla-cache"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
# The CLI runs' world banks (ctsac_jax/bank_store.py) go beside it, not to the user's folder.
os.environ.setdefault("CTSAC_BANK_CACHE", os.path.join(tempfile.gettempdir(),
                                                       "ctsac-jax-test-banks"))
# A size bound, as the commands set one (ctsac_jax/xla_cache.py): jax prunes the folder and
# locks it around every entry's read and write. jax refuses it without the filelock package.
try:
    import filelock  # noqa: F401

    os.environ.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(8 * 2 ** 30))
    from ctsac_jax.xla_cache import adopt  # entries an unbounded run wrote (xla_cache.py)

    adopt(os.environ["JAX_COMPILATION_CACHE_DIR"])
except ImportError:
    pass

import jax  # noqa: E402
import pytest  # noqa: E402

from ctsac_jax import compiled_memory  # noqa: E402

# A worker compiles hundreds of programs; each keeps mapped regions while a cache holds it, and
# past vm.max_map_count XLA aborts or segfaults (ctsac_jax/compiled_memory.py: a worker reached
# 62,800 of 65,530 in a passing run; the runs that crashed came later in the same tests). One
# test adds up to 7,300, so a quarter of the limit leaves room.
_RELEASE_AT = (compiled_memory.map_limit() or 0) // 4


def pytest_runtest_teardown(item, nextitem):
    n = compiled_memory.mapped_regions()
    if n is not None and _RELEASE_AT and n > _RELEASE_AT:
        compiled_memory.release()


from envs.config import EnvConfig  # noqa: E402


@pytest.fixture(scope="session")
def cfg():
    return EnvConfig(worlds_per_level=2, pairs_per_world=8)


@pytest.fixture(scope="session")
def bank(cfg):
    from envs.worlds import build_bank

    return build_bank(jax.random.PRNGKey(0), cfg)


@pytest.fixture(scope="session")
def field_bank():
    """A small bank with the pairs' path fields (env.progress_path): the demonstrator's and the
    privileged critic's tests share it."""
    from envs.worlds import build_bank

    cfg = EnvConfig(worlds_per_level=2, pairs_per_world=8, progress_path=True)
    return cfg, build_bank(jax.random.PRNGKey(5), cfg)


@pytest.fixture(scope="session")
def test_bank(cfg):
    from envs.test_worlds import build_test_bank

    return build_test_bank(cfg)


@pytest.fixture(scope="module")
def one_torch_thread():
    """Batch-1 torch beside JAX's thread pool on 2 cores: OpenMP spinning costs 100x. For the
    export tests (pytestmark = pytest.mark.usefixtures("one_torch_thread"))."""
    import torch

    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(prev)
