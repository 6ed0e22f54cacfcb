"""Fixtures of the live-view tests that drive the real JavaScript client."""

from __future__ import annotations

from pathlib import Path

from live_support import install_js_client, JsClient
import pytest


@pytest.fixture(scope='module')
def node_modules() -> Path:
    """Return the node_modules of the pinned @foxglove/ws-protocol client (installed once)."""
    return install_js_client()


@pytest.fixture
def js(node_modules: Path, tmp_path: Path) -> JsClient:
    """Return the JavaScript client, its scripts in ``tmp_path``."""
    return JsClient(node_modules, tmp_path)
