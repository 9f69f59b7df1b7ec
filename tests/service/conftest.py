"""Shared fixtures: one headless Chromium per module and a fresh page per test; one PostgreSQL server."""

from __future__ import annotations

import os

import pytest


@pytest.fixture(scope="module")
def browser():
    from tests.service.test_viewer import CHROMIUM_FLAGS, _chromium

    exe = _chromium()
    if exe is None:
        if os.environ.get("TRAILERPLAN_REQUIRE_BROWSER"):
            pytest.fail("TRAILERPLAN_REQUIRE_BROWSER is set but no chromium is installed")
        pytest.skip("no Chromium found (apt-get install -y chromium, or set TRAILERPLAN_CHROMIUM)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=CHROMIUM_FLAGS)
        yield b
        b.close()


@pytest.fixture
def page(browser):
    from tests.service.test_viewer import Page

    p = Page(browser)
    yield p
    p.close()


@pytest.fixture(scope="session")
def postgres():
    """One real PostgreSQL server for the session (skipped, or failed under REQUIRE_SYSTEM, without one)."""
    from tests.service.postgres import Postgres, required

    server = Postgres(required())
    try:
        yield server.start()
    finally:
        server.stop()  # whatever happened: no server outlives the session
