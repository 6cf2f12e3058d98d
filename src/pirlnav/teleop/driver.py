"""Driving the teleop page from Python in headless Chromium (selenium + Debian's chromedriver).

Used by the browser tests, the latency benchmark (bench/teleop_latency.py) and the README's
screenshot. `find_browser()` says why no browser can be driven, so callers can skip clearly.
"""

from __future__ import annotations

import shutil
import time

KEY_OF_ACTION = {
    "MOVE_FORWARD": "w",
    "TURN_LEFT": "a",
    "TURN_RIGHT": "d",
    "LOOK_UP": "q",
    "LOOK_DOWN": "e",
    "STOP": " ",
}


def find_browser() -> tuple[str, str] | str:
    """(chromium, chromedriver) paths, or a sentence saying what is missing."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[test]')"
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not browser or not driver:
        return (
            "no chromium / chromedriver on PATH (Debian: apt-get install chromium "
            "chromium-driver; `make install` tries this)"
        )
    return browser, driver


def chrome(width: int = 1180, height: int = 820, args: tuple[str, ...] = ()):
    """A headless Chromium WebDriver (the system's browser and driver, nothing downloaded);
    `args`: more command-line switches, e.g. --host-resolver-rules."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    found = find_browser()
    if isinstance(found, str):
        raise RuntimeError(found)
    options = webdriver.ChromeOptions()
    options.binary_location = found[0]
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        f"--window-size={width},{height}",
        "--hide-scrollbars",
        *args,
    ):
        options.add_argument(arg)
    return webdriver.Chrome(service=Service(found[1]), options=options)


def wait_for(driver, script: str, timeout: float = 30.0):
    """Poll a JavaScript expression until it is truthy; its value, or TimeoutError."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = driver.execute_script(f"return {script}")
        if value:
            return value
        time.sleep(0.01)
    raise TimeoutError(f"page never satisfied: {script}")


def open_page(driver, url: str) -> None:
    """Load the page and wait for its first episode."""
    driver.get(url)
    wait_for(driver, "window.teleop && window.teleop.state.session && !window.teleop.state.done")


def press_actions(
    driver, actions: list[str], keys: dict | None = None, timeout: float = 30.0
) -> list[dict]:
    """Press the key of each action (`keys` overrides KEY_OF_ACTION), one at a time, waiting
    for its frame; the page's latency records of these presses."""
    from selenium.webdriver.common.action_chains import ActionChains

    keys = {**KEY_OF_ACTION, **(keys or {})}
    start = driver.execute_script("return window.teleop.latencies.length")
    for k, action in enumerate(actions, 1):
        ActionChains(driver).send_keys(keys[action]).perform()
        wait_for(driver, f"window.teleop.latencies.length >= {start + k}", timeout)
    return driver.execute_script(f"return window.teleop.latencies.slice({start})")
