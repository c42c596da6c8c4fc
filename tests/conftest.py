"""Shared fixtures: one validated Renderer for the session, and a check after
every test that the Khronos validation layer said nothing."""
from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))  # tests/raycast.py

# Every renderer the tests create (in this process or in CLI subprocesses)
# runs with the validation layer on; `make test` sets it too.
os.environ.setdefault("VKPIPE_VALIDATION", "1")
# Pipeline caches go to a folder of this run, never the user's ~/.cache (removed when
# the run ends: pytest_unconfigure).
_CACHE_DIR = tempfile.mkdtemp(prefix="vkpipe-test-cache-")
os.environ["VKPIPE_CACHE_DIR"] = _CACHE_DIR

_validation_total = {"messages": 0}


@pytest.fixture(scope="session")
def renderer():
    from vkpipe.renderer import Renderer

    with Renderer(validation=True) as shared:
        yield shared
        _assert_clean(shared, 0)
    # Destruction can also produce messages; they are collected until the instance goes.
    _validation_total["messages"] += len(shared.validation_messages)
    assert not shared.validation_messages, shared.validation_messages


@pytest.fixture(autouse=True)
def _no_new_validation_messages(request):
    if "renderer" not in request.fixturenames:
        yield
        return
    shared = request.getfixturevalue("renderer")
    before = len(shared.validation_messages)
    yield
    _assert_clean(shared, before)


def _assert_clean(shared, before: int) -> None:
    new = shared.validation_messages[before:]
    assert not new, "Vulkan validation messages:\n" + "\n".join(new)


def pytest_terminal_summary(terminalreporter):
    terminalreporter.write_line(
        f"vkpipe: Vulkan validation layer on; messages in the shared renderer: "
        f"{_validation_total['messages']}")


def pytest_unconfigure(config):
    shutil.rmtree(_CACHE_DIR, ignore_errors=True)
