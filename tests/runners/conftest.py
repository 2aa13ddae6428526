"""Put the test-only plugin module on sys.path (worker processes inherit it via PYTHONPATH)."""

import os
import sys
from pathlib import Path

PLUGINS = str(Path(__file__).parent / "plugins")
if PLUGINS not in sys.path:
    sys.path.insert(0, PLUGINS)
os.environ["PYTHONPATH"] = os.pathsep.join([PLUGINS, *filter(None, [os.environ.get("PYTHONPATH")])])

import pytest  # noqa: E402

@pytest.fixture(scope="session")
def discovered():
    """Registries filled with the built-ins and the test plugin (once per session)."""
    from shapeuq.runners.discovery import discover

    return discover(("shapeuq_testplugin",))
