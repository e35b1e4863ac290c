"""``waveman robot``: the robot-side bridge (also ``python -m waveman.robot``, which needs no numpy)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from .backends import create_backend
from .behaviours import load_behaviours
from .bridge import Bridge, bind
from .config import ConfigError
from .g1_fake import register as register_fake
from .protocol import Verifier, load_key, parse_address
from .state_http import StateServer


def register(subparsers) -> None:
    p = subparsers.add_parser("robot", help="robot-side bridge: verify signed UDP gestures and act",
                              description="Listen for WaveMan gesture datagrams, verify them and drive a robot backend.")
    add_arguments(p)
    p.set_defaults(func=run)
    register_fake(subparsers)  # robot-sim: a fake G1 on DDS


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", default="127.0.0.1:9870", metavar="HOST:PORT",
                   help="UDP address to listen on (default 127.0.0.1:9870: loopback only)")
    p.add_argument("--key-file", help="file holding the shared key (else $WAVEMAN_KEY)")
    p.add_argument("--insecure", action="store_true", help="accept unsigned datagrams when no key is given")
    p.add_argument("--backend", choices=("log", "sim", "unitree", "g1-dds"), default="log")
    p.add_argument("--behaviours", metavar="MAP.toml", help="gesture -> behaviour overrides (TOML)")
    p.add_argument("--print-state", action="store_true", help="sim backend: print the robot state after each action")
    p.add_argument("--state-http", metavar="HOST:PORT", default=None,
                   help="sim backend: serve the robot state read-only at http://HOST:PORT/state (default off; "
                        "loopback only unless --state-http-allow-remote), e.g. for waveman dashboard --robot")
    p.add_argument("--state-http-allow-remote", action="store_true",
                   help="let --state-http bind a non-loopback address (the state is then readable from the network)")
    p.add_argument("--network-interface", help="unitree, g1-dds backends: the DDS network interface (e.g. eth0)")
    p.add_argument("--domain", type=int, default=0, help="g1-dds backend: DDS domain id 0..232 (default 0, as the SDK)")
    p.add_argument("--g1-timeout-s", type=float, default=1.0,
                   help="g1-dds backend: seconds a request waits for the G1's answer (default 1, as the SDK)")
    p.add_argument("--max-actions-per-s", type=float, default=2.0, help="rate limit of executed actions (default 2)")
    p.add_argument("--duration-s", type=float, help="exit after this many seconds (default: run until interrupted)")


def run(args: argparse.Namespace) -> int:
    behaviours = load_behaviours(args.behaviours)  # a file's errors first: the key is the last thing to fix
    key = load_key(args.key_file)
    verifier = Verifier(key, insecure=args.insecure)
    if args.max_actions_per_s <= 0:
        raise ValueError(f"--max-actions-per-s: must be positive, got {args.max_actions_per_s}")
    listen = parse_address(args.listen)
    state_http = _state_http_address(args)
    try:
        backend = create_backend(args.backend, print_state=args.print_state, network_interface=args.network_interface,
                                 domain_id=args.domain, timeout_s=args.g1_timeout_s)
    except RuntimeError as exc:  # BackendUnavailable: the SDK is not installed here
        print(f"waveman robot: error: {exc}", file=sys.stderr)
        return 2
    bridge = Bridge(verifier, backend, behaviours, max_actions_per_s=args.max_actions_per_s,
                    action_burst=max(1.0, args.max_actions_per_s * 1.5))
    sock = bind(listen)
    state_server = None
    if state_http is not None:
        try:
            state_server = StateServer(backend.state, state_http, allow_remote=args.state_http_allow_remote).start()
        except ValueError:
            sock.close()
            raise
    stop = threading.Event()
    # SIGTERM ends the loop cleanly (stop the robot, print the summary)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    host, port = sock.getsockname()[:2]
    listening = {"event": "listening", "address": f"{host}:{port}", "backend": backend.name, "signed": key is not None}
    if state_server is not None:
        listening["state_url"] = state_server.url
    bridge.emit(listening)
    try:
        bridge.serve(sock, duration_s=args.duration_s, stop=stop)
    except KeyboardInterrupt:
        pass
    finally:
        if state_server is not None:
            state_server.close()
        backend.stop("shutdown")
        backend.close()
        sock.close()
        bridge.emit({"event": "summary", **dict(bridge.counts)})
    return 0


def _state_http_address(args: argparse.Namespace) -> tuple[str, int] | None:
    """The ``--state-http`` address, or None when it is off (checked before anything binds)."""
    if args.state_http is None:
        if args.state_http_allow_remote:
            raise ValueError("--state-http-allow-remote: needs --state-http HOST:PORT")
        return None
    if args.backend not in ("sim", "g1-dds"):
        raise ValueError(f"--state-http: needs --backend sim or g1-dds (the {args.backend} backend keeps no state to serve)")
    return parse_address(args.state_http)  # StateServer refuses a non-loopback host without the flag


def main(argv: list[str] | None = None, prog: str = "python -m waveman.robot") -> int:
    """Entry point of ``python -m waveman.robot`` and of the ``waveman-robot.pyz`` zipapp (imports
    only the robot package; Python 3.8 or later)."""
    p = argparse.ArgumentParser(prog=prog, description="WaveMan robot-side bridge.")
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return run(args)
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"waveman robot: error: {exc}", file=sys.stderr)
        return 2
