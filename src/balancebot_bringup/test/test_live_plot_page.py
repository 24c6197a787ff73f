"""The live plot page (share/balancebot_bringup/web/live_plot.html) in headless Chromium.

The page speaks the Foxglove WebSocket protocol itself (JavaScript): a LiveView core on a free
port of 127.0.0.1 publishes a known /live_view/state sequence; Chromium (Debian's ``chromium``,
installed by .ci/run) opens the installed page; the DOM is read over the DevTools protocol
(balancebot_bringup.browser). The page must subscribe, count messages and show values that were
sent. No rclpy, nothing off loopback.
"""

from __future__ import annotations

import socket
import threading
import time

import pytest
from balancebot_bringup.browser import HeadlessPage, chromium_path, text_of
from balancebot_bringup.live_view import live_plot_path, live_plot_url

needs_chromium = pytest.mark.skipif(chromium_path() is None,
                                    reason='needs chromium (apt install chromium)')


@needs_chromium
def test_the_page_subscribes_and_shows_the_state_it_receives():
    pytest.importorskip('foxglove')
    from balancebot_bringup.live_view import LiveView

    view = LiveView(port=0)
    port = view.port
    sent: list[float] = []
    stop = threading.Event()

    def feed() -> None:
        k = 0
        while not stop.is_set():
            theta = round(0.5 + 0.001 * k, 3)      # a new, recognisable value per message
            sent.append(theta)
            view.update_state(k * 10_000_000, theta_deg=theta, theta_dot_dps=1.0, x_m=0.25,
                              speed_mps=0.125, torque_nm=-0.75)
            k += 1
            time.sleep(0.01)

    thread = threading.Thread(target=feed, daemon=True)
    thread.start()
    try:
        with HeadlessPage(live_plot_url('127.0.0.1', port)) as page:
            assert page.wait_for(lambda p: int(text_of(p, 'count') or 0) >= 5, 60.0)
            status = text_of(page, 'status')
            theta = float(text_of(page, 'theta_deg'))
            speed, torque = text_of(page, 'speed_mps'), text_of(page, 'torque_nm')
    finally:
        stop.set()
        thread.join()
        view.stop()
    assert status == f'connected to ws://127.0.0.1:{port}, subscribed to /live_view/state'
    assert theta in sent and theta > sent[0]          # a later message than the first
    assert speed == '0.125' and torque == '-0.750'


@needs_chromium
def test_without_a_server_the_page_says_it_is_not_connected():
    with socket.socket() as s:                      # a port nobody listens on
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    with HeadlessPage(live_plot_url('127.0.0.1', port)) as page:
        assert page.wait_for(lambda p: text_of(p, 'status').startswith('disconnected'), 60.0)
        assert text_of(page, 'count') == '0'


def test_the_page_is_installed_and_the_url_carries_the_server():
    page = live_plot_path()
    assert page.is_file() and page.name == 'live_plot.html'
    assert 'foxglove.sdk.v1' in page.read_text()      # the subprotocol the server accepts
    url = live_plot_url('127.0.0.1', 8765)
    assert url.startswith('file://') and url.endswith('?ws=ws%3A%2F%2F127.0.0.1%3A8765')
