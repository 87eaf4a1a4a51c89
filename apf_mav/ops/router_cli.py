"""``apf-mav router --config FILE``: a Zenoh router for a fleet (see :mod:`apf_mav.ops.router`).

Runs until SIGINT or SIGTERM. Under systemd (``Type=notify``) it sends ``READY=1`` once
it listens and ``STOPPING=1`` on the way out. Exit status: 0 stopped by a signal; 1 Zenoh
could not open the router (a port in use, a certificate that cannot be read); 2 a config
that cannot be used (every problem with its key path).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, type=Path, metavar="FILE",
                        help="router config (TOML): [router] and [zenoh] tables; "
                        "`apf-mav config show router` prints the shipped example")


def run(args: argparse.Namespace) -> int:
    from apf_mav.ops.router import RouterConfigError, load_router_config, run_router
    from apf_mav.ops.systemd import Notifier

    try:
        cfg = load_router_config(args.config)
    except RouterConfigError as exc:
        print(f"apf-mav router: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    notifier = Notifier()
    try:
        return run_router(cfg, stop, on_ready=lambda: notifier.ready(
            f"routing on {', '.join(cfg.zenoh.listen)}"))
    except (ConnectionError, ValueError) as exc:
        print(f"apf-mav router: {exc}", file=sys.stderr)
        return 1
    finally:
        notifier.stopping()
        notifier.close()
        for s, h in old.items():
            signal.signal(s, h)
