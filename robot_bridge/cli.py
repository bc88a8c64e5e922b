"""`handover-console bridge` and `router`: the robot-side process and the Zenoh router (thin layers over
`robot_bridge.bridge` and `robot_bridge.router`)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register_bridge(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "bridge",
        help="run the robot side: a simulated or replayed Fetch on the Zenoh link",
        description="Publish pose frames and robot state for one robot and execute the server's commands.",
    )
    p.add_argument(
        "--backend",
        choices=("sim", "replay", "ros"),
        default="sim",
        help="sim: simulated Fetch + participant (default); replay: play a FACT CSV (--file); "
        "ros: a Fetch on ROS 1 (docs/ROBOTS.md)",
    )
    p.add_argument(
        "--ros-config", type=Path, metavar="TOML", help="ros: topics, frames, speeds (Fetch defaults)"
    )
    p.add_argument("--robot", required=True, metavar="ID", help="robot id, e.g. fetch1 (a key chunk: no '/')")
    p.add_argument(
        "--connect", action="append", default=[], metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447"
    )
    p.add_argument(
        "--listen", action="append", default=[], metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7448"
    )
    p.add_argument(
        "--rate", type=float, default=30.0, metavar="HZ", help="pose frame and state rate (default 30)"
    )
    p.add_argument("--file", type=Path, metavar="CSV", help="FACT CSV to play (replay backend)")
    p.add_argument("--autoplay", action="store_true", help="replay: play at once (default: wait for RESUME)")
    p.add_argument(
        "--speed", type=float, default=1.0, metavar="X", help="time scale (replay 10 = 10x real time)"
    )
    p.add_argument("--seed", type=int, default=0, help="simulator seed")
    p.add_argument("--participant", type=int, default=0, metavar="N", help="simulated participant index")
    p.add_argument("--pose-dtype", choices=("float64", "float32"), default="float64")
    p.add_argument(
        "--heartbeat-timeout",
        type=float,
        default=None,
        metavar="S",
        help="hold a moving robot after this much server silence (default 0.3, at most 0.48)",
    )
    p.add_argument("--zenoh-config", type=Path, metavar="FILE", help="Zenoh JSON5 config (TLS, usrpwd, ACL)")
    p.add_argument(
        "--log-level", default="INFO", type=str.upper, choices=("DEBUG", "INFO", "WARNING", "ERROR")
    )
    p.set_defaults(func=run_bridge_command)


def run_bridge_command(args: argparse.Namespace) -> int:
    import logging

    from robot_bridge.bridge import BridgeConfig, DuplicateRobotError, build_backend, run_bridge
    from robot_bridge.link import LinkConfig, LinkConfigError
    from robot_bridge.protocol import robot_prefix

    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if not args.connect and not args.listen:
        raise SystemExit("handover-console bridge: error: give --connect ENDPOINT and/or --listen ENDPOINT")
    try:
        link = LinkConfig(
            connect=tuple(args.connect), listen=tuple(args.listen), config_file=args.zenoh_config
        )
        timeout = {} if args.heartbeat_timeout is None else {"heartbeat_timeout_s": args.heartbeat_timeout}
        config = BridgeConfig(
            robot_id=args.robot,
            link=link,
            rate_hz=args.rate,
            pose_dtype=args.pose_dtype,
            speed=args.speed,
            **timeout,
        )
        robot_prefix(args.robot)  # validates the id
        if args.backend == "ros":  # its own builder: rospy runs in an adapter process (robot_bridge/ros/)
            from robot_bridge.ros.backend import RosBackend
            from robot_bridge.ros.config import load_ros_config

            backend = RosBackend.create(load_ros_config(args.ros_config))
        else:
            backend = build_backend(
                args.backend,
                seed=args.seed,
                participant=args.participant,
                file=args.file,
                autoplay=args.autoplay,
            )
        run_bridge(config, backend)
    except (LinkConfigError, DuplicateRobotError, ValueError, OSError) as exc:
        raise SystemExit(f"handover-console bridge: error: {exc}") from None
    return 0


def register_router(subparsers: argparse._SubParsersAction) -> None:
    from robot_bridge.router import DEFAULT_LISTEN

    p = subparsers.add_parser(
        "router",
        help="run a Zenoh router so robots on another subnet reach the server (docs/NETWORK.md)",
        description="Route the Zenoh link between robots and console servers that connect to this process.",
    )
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"endpoint to accept robots and servers on (repeatable; default {DEFAULT_LISTEN}, or the "
        "config file's)",
    )
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="Zenoh JSON5 config (TLS, usrpwd, ACL: examples/zenoh-secure/router.json5)",
    )
    p.set_defaults(func=run_router_command)


def run_router_command(args: argparse.Namespace) -> int:
    import signal
    import threading

    from robot_bridge.link import LinkConfigError
    from robot_bridge.router import one_line, router_link, run_router

    try:
        link = router_link(args.listen, args.config)
    except LinkConfigError as exc:
        raise SystemExit(f"handover-console router: error: {one_line(exc)}") from None
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    try:
        run_router(link, stop, on_ready=lambda line: print(line, flush=True))
    except LinkConfigError as exc:
        raise SystemExit(f"handover-console router: error: {one_line(exc)}") from None
    print("router stopped", flush=True)
    return 0
