import os

import pytest


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", help="also run paper-size slow tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason="slow: use --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    """Each test session calibrates, tunes and stores runs in its own folders (nothing stale)."""
    if "AOBENCH_TEST_CACHE" in os.environ:
        os.environ["AOBENCH_CACHE"] = os.environ["AOBENCH_TEST_CACHE"]
    else:
        os.environ["AOBENCH_CACHE"] = str(tmp_path_factory.mktemp("aobench-cache"))
    os.environ["AOBENCH_STORE"] = str(tmp_path_factory.mktemp("aobench-store"))
    os.environ["AOBENCH_ARCHIVE"] = ""  # off: a test archives into folders it names
