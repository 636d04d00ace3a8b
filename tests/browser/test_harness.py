"""The browser harness itself: a page that never connects fails fast and says what it showed."""

from __future__ import annotations

import time

import pytest

from tests.fixtures.browser import wait_connected, warm_up

pytestmark = pytest.mark.browser


def test_wait_connected_fails_with_what_the_page_showed(browser_page):
    browser_page.set_content("<html><title>not viser</title><body>nothing here</body></html>")
    browser_page.evaluate("() => console.log('a console line')")
    t0 = time.perf_counter()
    with pytest.raises(AssertionError) as err:
        wait_connected(browser_page, timeout_s=1.0)
    assert time.perf_counter() - t0 < 10
    msg = str(err.value)
    assert "did not show 'Connected' within 1 s" in msg and "not viser" in msg and "nothing here" in msg
    assert "a console line" in msg


def test_warm_up_connects_and_draws_a_bare_viser_page(chromium):
    assert 0 < warm_up(chromium) < 60  # warm now: the session's fixture paid the cold start
