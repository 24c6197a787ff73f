"""Screenshot of the live plot page watching a running graph (README's picture).

    python tools/live_plot_screenshot.py --out docs/img/live_plot.png [--after 8] [--drive]

Starts ``python -m balancebot_bringup.runners --mode realtime --live-view`` (case1 or, with
``--drive``, the drive scenario; mjaya-dflc), opens ``share/balancebot_bringup/web/live_plot.html``
in headless Chromium (Debian package ``chromium``) on loopback, waits for its first message plus
``--after`` seconds of wall time and saves what the page shows (balancebot_bringup.browser).
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--out', type=Path, default=Path('docs/img/live_plot.png'))
    ap.add_argument('--after', type=float, default=8.0,
                    help='wall seconds after the first message')
    ap.add_argument('--controller', default='mjaya-dflc')
    ap.add_argument('--drive', action='store_true', help='the drive scenario instead of case1')
    args = ap.parse_args(argv)
    if args.after <= 0:
        print('live_plot_screenshot: --after must be > 0', file=sys.stderr)
        return 2
    import time

    from balancebot_bringup.browser import HeadlessPage, text_of
    from balancebot_bringup.live_view import live_plot_url

    port = free_port()
    cmd = [sys.executable, '-m', 'balancebot_bringup.runners', '--controller', args.controller,
           '--mode', 'realtime', '--live-view', '--live-view-port', str(port),
           '--scenario', 'drive' if args.drive else 'case1', '--episode-duration', '60']
    if args.drive:
        cmd.append('--drive')
    graph = subprocess.Popen(cmd, env=dict(os.environ), start_new_session=True,
                             stdout=subprocess.DEVNULL)
    try:
        with HeadlessPage(live_plot_url('127.0.0.1', port)) as page:
            # The graph starts slowly on a loaded machine; the page reconnects every second.
            if not page.wait_for(lambda p: text_of(p, 'count') not in ('', '0'), 180.0):
                print('live_plot_screenshot: no /live_view/state message within 180 s',
                      file=sys.stderr)
                return 1
            time.sleep(args.after)
            page.screenshot(args.out)
    finally:
        os.killpg(graph.pid, signal.SIGINT)
        try:
            graph.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(graph.pid, signal.SIGKILL)
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
