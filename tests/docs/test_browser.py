"""The built site opened in headless Chromium: an env page and a figure render.

Needs the system's chromium and chromedriver (Debian: ``apt-get install chromium
chromium-driver``; ``.ci/run`` installs them). Without them the test is skipped with
that reason, except under ``CI=true``, where it fails: CI must run it.
"""

import functools
import http.server
import os
import shutil
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOTS = ROOT / "build" / "docs-screenshots"


def _browser_paths():
    browser = next(
        (p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p),
        None,
    )
    return browser, shutil.which("chromedriver")


@pytest.fixture(scope="module")
def driver():
    browser, chromedriver = _browser_paths()
    if not (browser and chromedriver):
        reason = f"headless Chromium needed (chromium: {browser}, chromedriver: {chromedriver})"
        if os.environ.get("CI", "").lower() in {"true", "1", "yes"}:
            pytest.fail(f"{reason}: CI must run the browser test (.ci/run installs them)")
        pytest.skip(f"{reason}; apt-get install chromium chromium-driver")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1280,1000"):
        options.add_argument(arg)
    # the driver found on the PATH, never one that Selenium Manager would download
    drv = webdriver.Chrome(service=Service(executable_path=chromedriver), options=options)
    drv.set_page_load_timeout(60)
    yield drv
    drv.quit()


@pytest.fixture(scope="module")
def server(site):
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(site))

    class Quiet(handler.func):
        def log_message(self, *args):  # keep pytest's output readable
            pass

    httpd = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Quiet, directory=str(site))
    )
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


def _screenshot(driver, name):
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / name
    assert driver.save_screenshot(str(path))
    import imageio.v3 as iio

    image = iio.imread(path)
    assert image.shape[0] >= 500 and image.shape[1] >= 1000
    # a rendered page, not a blank one: the theme's header and text give many colours
    assert len({tuple(px) for px in image[::7, ::7, :3].reshape(-1, 3)}) > 20
    return path


def _open_and_find(driver, url, selector, tries=3, wait_s=20):
    """The elements matching selector once the page shows them, [] if it never does.

    A loaded tab is asked again (up to tries times): on a loaded CI host the browser once
    returned from get() with a page that had none of the built page's images.
    """
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    for _ in range(tries):
        driver.get(url)
        try:
            return WebDriverWait(driver, wait_s).until(
                lambda d: d.find_elements(By.CSS_SELECTOR, selector)
            )
        except TimeoutException:
            continue
    return []


def test_env_page_renders_its_spec(driver, server):
    from selenium.webdriver.common.by import By

    driver.get(f"{server}/envs/FisheyeServo-v0/")
    title = driver.find_element(By.CSS_SELECTOR, "article h1")
    assert title.text.strip().startswith("vsgym/FisheyeServo-v0")
    assert title.is_displayed()
    article = driver.find_element(By.CSS_SELECTOR, "article").text
    assert "vsgym.envs.servo_env:ServoEnv" in article
    assert "Reward" in article and "Episode end" in article
    # the theme's stylesheet applied (a missing asset leaves the default serif page)
    header = driver.find_element(By.CSS_SELECTOR, "header.md-header")
    assert header.value_of_css_property("position") in {"sticky", "fixed"}
    _screenshot(driver, "env-page.png")


def test_a_reproduction_figure_renders(driver, server, site):
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.common.by import By

    built = (site / "reproductions" / "tahri2010" / "index.html").read_text(encoding="utf-8")
    assert "<img" in built, "the built page holds its figures"
    images = _open_and_find(driver, f"{server}/reproductions/tahri2010/", "article img")
    assert images, (
        "the Tahri 2010 page shows its figures; the browser shows "
        f"{driver.current_url!r}, title {driver.title!r}: "
        f"{driver.find_element(By.TAG_NAME, 'body').text[:400]!r}"
    )
    figure = images[0]
    driver.execute_script("arguments[0].scrollIntoView();", figure)
    from selenium.webdriver.support.ui import WebDriverWait

    # decoded within 20 s (0 until then), not only present in the page
    decoded = "return arguments[0].complete && arguments[0].naturalWidth;"
    try:
        loaded = WebDriverWait(driver, 20).until(lambda d: d.execute_script(decoded, figure))
    except TimeoutException:
        loaded = 0
    assert loaded and loaded > 100, "the figure loaded and decoded"
    assert figure.size["width"] > 100 and figure.size["height"] > 50
    _screenshot(driver, "figure-page.png")
