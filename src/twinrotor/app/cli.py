"""``twinrotor app``: serve the browser app (the subcommand's parser and handler)."""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser"]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "app",
        help="serve the browser app to tune the controllers and watch the rig",
        description="Serve the twinrotor browser app (Panel) at http://HOST:PORT/ and open "
        "it in the browser. Needs the optional extra: pip install '.[app]' from a clone.",
    )
    p.add_argument("--port", type=int, default=5006, help="TCP port (default 5006)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1, this machine only)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    p.add_argument("--log", metavar="PATH",
                   help="a measured log to lay over the plots of every page: a `twinrotor run` "
                   "folder, or a CSV/Parquet with t and some of psi, phi, psi_ref, phi_ref, "
                   "u_m, u_t, omega_m, omega_t")
    p.set_defaults(handler=_app)


def _app(args: argparse.Namespace) -> int:
    from twinrotor.app import LOOPBACK

    if not 0 < args.port < 65536:
        raise ValueError(f"--port must be in 1..65535, got {args.port}")
    try:
        import panel  # noqa: F401
    except ImportError:
        print("twinrotor: error: the app needs Panel: pip install '.[app]' (from a clone)",
              file=sys.stderr)
        return 2
    if args.host not in LOOPBACK:
        print(f"twinrotor: warning: --host {args.host} serves the app beyond this machine: "
              "anyone who can reach the port can run simulations on it", file=sys.stderr)
    from twinrotor.app import serve

    log = None
    if args.log is not None:
        from twinrotor.app.measured import read_measured

        log = read_measured(args.log)  # a log it cannot read stops here, in one line
        print(f"twinrotor app: laying {log.name} over the plots ({log.rows} rows)", flush=True)
    print(f"twinrotor app: serving at http://{args.host}:{args.port}/ (Ctrl-C stops it)",
          flush=True)  # fmt: skip
    serve(port=args.port, host=args.host, open_browser=not args.no_browser, log=log)
    return 0
