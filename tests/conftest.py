import pytest

from tests.checks import MapTruth
from trailerplan.maps.bundled import load_map
from trailerplan.maps.geometry import GeometryCache


@pytest.fixture(scope="session")
def geometry_cache():
    return GeometryCache(capacity=8)


@pytest.fixture(scope="session")
def truths():
    """Independent map truth per bundled map, built once per test session."""
    built = {}

    def get(name):
        if name not in built:
            built[name] = MapTruth(load_map(name))
        return built[name]

    return get
