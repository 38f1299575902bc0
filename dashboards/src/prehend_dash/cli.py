"""The `prehend-dash` command."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import List, Optional

from prehend_client import DEFAULT_ENDPOINT, PrehendError, connect


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="prehend-dash", description="Prehend dashboards over Zenoh")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument(
            "--connect",
            action="append",
            metavar="EP",
            help=f"Zenoh endpoint of the coordinator or a router (repeatable; default {DEFAULT_ENDPOINT} "
            "or $PREHEND_CONNECT)",
        )
        sp.add_argument(
            "--zenoh-config",
            metavar="FILE",
            help="zenoh json5 config (mode, TLS certificates; e.g. a secured deployment's client.json5); "
            "--connect replaces its endpoints",
        )
        sp.add_argument("--prefix", default="prehend", help="key prefix of the deployment (default prehend)")
        sp.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for each reply")

    live = sub.add_parser("live", help="serve the live web dashboard")
    common(live)
    live.add_argument("--port", type=int, default=8050)
    live.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    live.add_argument("--interval-ms", type=int, default=1000, help="page refresh period")

    snap = sub.add_parser("snapshot", help="write an experiment's curves as a PNG")
    common(snap)
    snap.add_argument("id", help="experiment id, e.g. smoke-1")
    snap.add_argument("--out", required=True, type=Path, help="PNG file to write")
    snap.add_argument("--follow", action="store_true", help="wait for the experiment to end, collecting its live curve points")
    snap.add_argument("--window", type=int, default=None, help="moving-average window (default automatic; 1: as published)")
    rep = sub.add_parser("report", help="write an experiment's report figures and first table as a PNG")
    common(rep)
    rep.add_argument("id", help="experiment id, e.g. adaptation-quick-1")
    rep.add_argument("--out", required=True, type=Path, help="PNG file to write")
    return p


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    waiting = False
    while True:
        try:
            client = connect(args.connect, prefix=args.prefix, timeout=args.timeout, config=args.zenoh_config)
            break
        except PrehendError as e:
            if args.command != "live":
                print(f"prehend-dash: {e.message}", file=sys.stderr)
                return 2
            # The dashboard may be started before the coordinator: wait for it.
            if not waiting:
                print(f"prehend-dash: {e.message}; retrying every 2 s (Ctrl-C to stop)", file=sys.stderr, flush=True)
                waiting = True
            try:
                time.sleep(2)
            except KeyboardInterrupt:
                return 130
    try:
        if args.command == "report":
            from .report_view import report_png

            print(report_png(client, args.id, args.out))
            return 0
        if args.command == "snapshot":
            from .snapshot import snapshot

            out = snapshot(client, args.id, args.out, args.window, args.follow)
            print(out)
            return 0
        from .live import build_app
        from .monitor import Monitor

        try:
            client.experiments()
        except PrehendError as e:
            print(f"prehend-dash: warning: {e} (the page keeps retrying)", file=sys.stderr)
        monitor = Monitor(client).start()
        app = build_app(monitor, client.endpoints, interval_ms=args.interval_ms)
        print(f"Prehend dashboard: http://{args.host}:{args.port}/", flush=True)
        app.run(host=args.host, port=args.port, debug=False)
        return 0
    except PrehendError as e:
        print(f"prehend-dash: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        client.close()


if __name__ == "__main__":
    sys.exit(main())
