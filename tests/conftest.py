"""What every test module shares: the ``slow`` mark runs only with ``AGRIDEM_SLOW=1``."""
import os

import pytest


def pytest_collection_modifyitems(config, items):
    if os.environ.get("AGRIDEM_SLOW"):
        return
    skip = pytest.mark.skip(reason="slow: set AGRIDEM_SLOW=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
