"""The web page in a real headless browser (Debian's chromium + chromium-driver via Selenium):
the AGV moves on the drawn track while the simulator runs, and the buttons act on the running
simulator (Add to Q, Set EDF / Set FIFO, Reset), checked on the page and over the protocol."""

from __future__ import annotations

import json
import os
import shutil
import time
import urllib.parse
import urllib.request

import pytest
from kit.shim_harness import scenario_file, sim_endpoint

from apds_ros2 import constants as c

pytestmark = pytest.mark.system

CHROMIUM = shutil.which('chromium')
DRIVER = shutil.which('chromedriver')
assert CHROMIUM and DRIVER, ('no headless browser: ./apds setup installs it '
                             '(scripts/system_packages.sh: chromium, chromium-driver)')
FLAGS = ('--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync',
         '--window-size=900,1000')


def post(url: str, path: str) -> dict:
    req = urllib.request.Request(url + path, method='POST')
    with urllib.request.urlopen(req, timeout=5) as r:
        return json.loads(r.read())


def get(url: str, path: str) -> dict:
    with urllib.request.urlopen(url + path, timeout=5) as r:
        return json.loads(r.read())


def velocity(url: str, topic: str, value: float) -> None:
    post(url, f'{topic}?{urllib.parse.urlencode({"Float64": value})}')


@pytest.fixture
def browser(tmp_path):
    os.environ.setdefault('SE_OFFLINE', 'true')      # Selenium Manager: never download
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
    options = Options()
    options.binary_location = CHROMIUM
    for flag in FLAGS:
        options.add_argument(flag)
    options.add_argument(f'--user-data-dir={tmp_path / "chromium"}')
    options.set_capability('goog:loggingPrefs', {'browser': 'ALL'})
    driver = webdriver.Chrome(options=options, service=Service(executable_path=DRIVER))
    driver.set_page_load_timeout(20)
    try:
        yield driver
    finally:
        driver.quit()


def until(driver, predicate, timeout: float = 10.0, what: str = ''):
    from selenium.webdriver.support.ui import WebDriverWait
    return WebDriverWait(driver, timeout, poll_frequency=0.05).until(
        lambda d: predicate(d), message=f'timed out waiting for {what}')


def agv(driver) -> tuple[float, float]:
    el = driver.find_element('id', 'agv')
    return float(el.get_attribute('data-x') or 'nan'), float(el.get_attribute('data-y') or 'nan')


def test_page_shows_the_agv_moving_and_its_buttons_drive_the_simulator(browser, tmp_path):
    scenario = scenario_file(tmp_path / 'empty.yaml', [], max_time=100000.0,
                             all_delivered=False)
    with sim_endpoint(scenario=scenario, rtf=5.0) as ep:
        world, url = ep.sim.world, ep.url
        browser.get(url + '/ui/')
        until(browser, lambda d: 'simulator running' in d.find_element('id', 'status').text,
              what='the page to hear the simulator')
        assert len(browser.find_elements('css selector', '#road path')) == 4
        assert len(browser.find_elements('css selector', '#places .house')) == 3
        assert browser.find_element('id', 'pickup-label').text == 'Pickup Station'
        x0, y0 = agv(browser)
        assert (x0, y0) == pytest.approx((world.track.pickup.x, world.track.pickup.y))

        # A scripted driver (a course program would do the same): down the left side.
        velocity(url, c.Y_VELOCITY, 15.0)
        until(browser, lambda d: agv(d)[1] > y0 + 10, what='the AGV to move on the page')
        y1 = agv(browser)[1]
        until(browser, lambda d: agv(d)[1] > y1 + 5, what='the AGV to keep moving')
        assert browser.find_element('id', 'vy').text == '15'
        transform = browser.find_element('id', 'agv').get_attribute('transform')
        assert transform.startswith('translate(')
        velocity(url, c.Y_VELOCITY, 0.0)

        # Add to Q: a package in the simulator's queue and in the page's list.
        browser.find_element('id', 'btn-add').click()
        queue = until(browser, lambda d: get(url, '/request')['List'], what='a queued package')
        pid = queue[0]['id']
        assert [p.id for p in world.queue] == [pid]
        until(browser, lambda d: d.find_elements('css selector', f'#queue tr[data-id="{pid}"]'),
              what='the package in the page\'s queue')
        assert browser.find_element('id', 'queue-ids').text == str(pid)
        assert 'Add to Q: package' in browser.find_element('id', 'message').text

        # Set EDF / Set FIFO switch the simulator's algorithm.
        browser.find_element('id', 'btn-edf').click()
        until(browser, lambda d: d.find_element('id', 'algorithm').text == 'EDF', what='EDF')
        assert world.algorithm == c.EDF and get(url, '/algorithm')['String'] == c.EDF
        browser.find_element('id', 'btn-fifo').click()
        until(browser, lambda d: d.find_element('id', 'algorithm').text == 'FIFO', what='FIFO')
        assert world.algorithm == c.FCFS

        browser.save_screenshot(str(tmp_path / 'page.png'))
        shots = os.environ.get('APDS_SCREENSHOT_DIR')
        if shots:
            browser.save_screenshot(os.path.join(shots, 'apds-web-ui.png'))

        # Reset: the queue empties and the AGV is back at the station.
        t_before = world.time
        browser.find_element('id', 'btn-reset').click()
        until(browser, lambda d: not d.find_elements('css selector', '#queue tr'),
              what='an empty queue on the page')
        until(browser, lambda d: agv(d)[1] == pytest.approx(world.track.pickup.y),
              what='the AGV back at the station')
        assert world.queue == [] and get(url, '/request')['List'] == []
        time.sleep(0.3)
        assert world.time > t_before                    # the clock runs on

        errors = [e for e in browser.get_log('browser') if e['level'] == 'SEVERE']
        assert errors == [], errors
