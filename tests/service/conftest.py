"""Fixtures the browser tests share: one headless Chromium per module, a fresh page per test."""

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
