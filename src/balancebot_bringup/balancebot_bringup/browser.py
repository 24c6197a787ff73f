"""Headless Chromium over the Chrome DevTools protocol, on loopback only.

Used by the live plot page's test and by ``tools/live_plot_screenshot.py``: open a page, evaluate
JavaScript in it, take a PNG screenshot. Needs Debian's ``chromium`` (``/usr/bin/chromium``); the
debugging port binds 127.0.0.1, the flags keep Chromium off the network (no component updates,
sync or background connections).
"""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

FLAGS = ('--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync',
         '--hide-scrollbars')


#: Attempts to remove the temporary profile after Chromium exited (0.2 s apart).
PROFILE_REMOVE_ATTEMPTS = 10


class BrowserError(RuntimeError):
    """Chromium is missing, did not start, or a DevTools call failed (the message says why)."""


def chromium_path() -> str | None:
    """The Chromium executable on PATH, else None."""
    return shutil.which('chromium') or shutil.which('chromium-browser')


class HeadlessPage:
    """One page in a headless Chromium of its own (context manager)."""

    def __init__(self, url: str, *, size: tuple[int, int] = (980, 660),
                 start_timeout_s: float = 60.0) -> None:
        self.url, self.size, self.start_timeout_s = url, size, start_timeout_s
        self._ids = iter(range(1, 2**31))

    def __enter__(self) -> HeadlessPage:
        from websockets.sync.client import connect

        chromium = chromium_path()
        if chromium is None:
            msg = 'chromium not found on PATH (Debian: apt install chromium)'
            raise BrowserError(msg)
        self._profile = tempfile.TemporaryDirectory(prefix='balancebot-chromium-')
        self._proc = subprocess.Popen(
            [chromium, *FLAGS, f'--user-data-dir={self._profile.name}',
             f'--window-size={self.size[0]},{self.size[1]}',
             '--remote-debugging-address=127.0.0.1', '--remote-debugging-port=0', self.url],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            port = self._devtools_port()
            with urllib.request.urlopen(f'http://127.0.0.1:{port}/json/list', timeout=10) as r:
                pages = [p for p in json.load(r) if p.get('type') == 'page']
            if not pages:
                msg = 'chromium opened no page'
                raise BrowserError(msg)
            self._ws = connect(pages[0]['webSocketDebuggerUrl'], max_size=None).__enter__()
        except BaseException:
            self._stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self._ws.close()
        self._stop()

    def _stop(self) -> None:
        self._proc.terminate()
        try:
            self._proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout=10)
        # Chromium's helper processes can still write into the profile for a moment after the
        # browser process exited ("Directory not empty" under load): retry, then let it go.
        for _ in range(PROFILE_REMOVE_ATTEMPTS):
            try:
                self._profile.cleanup()
                return
            except OSError:
                time.sleep(0.2)
        shutil.rmtree(self._profile.name, ignore_errors=True)

    def _devtools_port(self) -> int:
        active = Path(self._profile.name) / 'DevToolsActivePort'
        end = time.monotonic() + self.start_timeout_s
        while time.monotonic() < end:
            if self._proc.poll() is not None:
                msg = f'chromium exited with code {self._proc.returncode} before it listened'
                raise BrowserError(msg)
            text = active.read_text() if active.is_file() else ''
            if text.strip():
                return int(text.split()[0])
            time.sleep(0.1)
        msg = f'chromium did not open its DevTools port within {self.start_timeout_s} s'
        raise BrowserError(msg)

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        """One DevTools call; its ``result`` (raises BrowserError on an error answer)."""
        ident = next(self._ids)
        self._ws.send(json.dumps({'id': ident, 'method': method, 'params': params}))
        while True:
            reply = json.loads(self._ws.recv(timeout=30))
            if reply.get('id') == ident:
                if 'error' in reply:
                    msg = f'{method}: {reply["error"]}'
                    raise BrowserError(msg)
                return reply['result']

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (None if it has none)."""
        return self.call('Runtime.evaluate', expression=expression,
                         returnByValue=True).get('result', {}).get('value')

    def wait_for(self, predicate: Callable[[HeadlessPage], bool], timeout_s: float) -> bool:
        """Poll ``predicate(self)`` every 0.1 s until true or ``timeout_s``; its last value."""
        end = time.monotonic() + timeout_s
        while True:
            if predicate(self):
                return True
            if time.monotonic() >= end:
                return False
            time.sleep(0.1)

    def screenshot(self, out: Path) -> None:
        """Write a PNG of the page to ``out``."""
        shot = self.call('Page.captureScreenshot', format='png')
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(base64.b64decode(shot['data']))


def text_of(page: HeadlessPage, element_id: str) -> str:
    """``textContent`` of the element with that id ('' when it does not exist yet)."""
    value = page.evaluate(f"(document.getElementById({json.dumps(element_id)}) || "
                          "{textContent: ''}).textContent")
    return str(value or '')
