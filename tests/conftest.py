import os
import sys
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
# The CLI, called in-process, would switch JAX's persistent compilation cache on for the
# whole test session (idm_jax.cli._enable_compile_cache); the tests of that cache run in
# subprocesses with their own setting.
os.environ.setdefault("IDM_JAX_CACHE_DIR", "off")
sys.path.insert(0, str(Path(__file__).parent))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)


import pytest  # noqa: E402


def pytest_collection_modifyitems(config, items):
    # `long`: full-size runs of many minutes each (the README's tables come from the
    # scripts in scripts/); they run only with IDM_LONG_TESTS=1, to keep CI's suite short.
    if os.environ.get("IDM_LONG_TESTS", "0") == "1":
        return
    skip = pytest.mark.skip(reason="long: set IDM_LONG_TESTS=1 to run")
    for item in items:
        if "long" in item.keywords:
            item.add_marker(skip)
