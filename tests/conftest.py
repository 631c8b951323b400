import pytest

from support import ROOT, SHARED_MESHES, load_obj, shared_mesh  # noqa: F401  (re-exported for tests)


@pytest.fixture
def rng():
    import numpy as np
    return np.random.default_rng(1234)
