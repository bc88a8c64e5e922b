"""`handover-console serve` and `demo`: the console server (a thin layer over server.serve)."""

from __future__ import annotations

import argparse
from pathlib import Path

from server.cli.records import DB_HELP


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "serve", help="run the console server (settings: --config TOML and HANDOVER_* variables)"
    )
    _server_options(p)
    p.add_argument(
        "--new-tokens", action="store_true", help="replace the generated role tokens and print new login URLs"
    )
    p.set_defaults(func=_serve)

    p = subparsers.add_parser("demo", help="server + a simulated Fetch and participant + the default model")
    _server_options(p)
    p.add_argument("--robot", default="fetch1", metavar="ID")
    p.add_argument("--no-open", action="store_true", help="do not open a browser (scripted use)")
    p.add_argument(
        "--secure",
        action="store_true",
        help="run the robot link with the shipped secure configs (mutual TLS, passwords, access control)",
    )
    p.add_argument(
        "--backend",
        choices=("sim", "ros"),
        default="sim",
        help="ros: the ROS backend through a roscore of its own and the fake Fetch node (docs/ROBOTS.md)",
    )
    p.add_argument("--ros-config", metavar="FILE.toml", help="with --backend ros: the ROS backend's config")
    p.set_defaults(func=_demo)


def _server_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE.toml", help="settings file (see docs/API.md, Settings)")
    p.add_argument("--host", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="HTTP port (default 8000; 0 = any free port)")
    p.add_argument("--db", help=DB_HELP)
    p.add_argument("--zenoh-listen", action="append", metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447")
    p.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT")
    p.add_argument("--model", metavar="DIR", help="policy bundle (default: the bundled default model)")
    p.add_argument("--no-scene", action="store_true", help="no viser 3D view")


def _settings_from(args: argparse.Namespace, **extra):
    from server.settings import SettingsError, load_settings

    overrides = dict(
        host=args.host,
        port=args.port,
        database=args.db,
        zenoh_listen=args.zenoh_listen,
        zenoh_connect=args.zenoh_connect,
        model_path=args.model,
        **extra,
    )
    if args.no_scene:
        overrides["scene_enabled"] = False
    try:
        return load_settings(args.config, **overrides)
    except SettingsError as exc:
        raise SystemExit(f"handover-console {args.command}: error: {exc}") from None


def _run(args: argparse.Namespace, fn) -> int:
    import logging

    from server.settings import SettingsError

    try:
        logging.basicConfig(level="INFO", format="%(asctime)s %(levelname)s %(name)s: %(message)s")
        fn()
    except SettingsError as exc:
        raise SystemExit(f"handover-console {args.command}: error: {exc}") from None
    except KeyboardInterrupt:
        pass
    return 0


def _serve(args: argparse.Namespace) -> int:
    from server.serve import serve

    settings = _settings_from(args)
    return _run(args, lambda: serve(settings, rotate_tokens=args.new_tokens))


def _demo(args: argparse.Namespace) -> int:
    from server.serve import demo

    extra = {}
    if not args.model:
        from policy.bundle import default_bundle_path

        if not default_bundle_path().is_dir():
            print(
                f"note: no default model at {default_bundle_path()}; the demo proposes with the constant policy"
            )
            extra["policy"] = "constant"
    settings = _settings_from(args, **extra)
    ros_config = Path(args.ros_config) if args.ros_config else None
    return _run(
        args,
        lambda: demo(
            settings,
            robot_id=args.robot,
            open_browser=not args.no_open,
            secure=args.secure,
            backend=args.backend,
            ros_config=ros_config,
        ),
    )
