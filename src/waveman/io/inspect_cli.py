"""``waveman inspect BUNDLE``: print what a .wvm model bundle holds, without loading the model."""

from __future__ import annotations

import argparse
import json

from .bundle_info import format_bundle, inspect_bundle


def register(subparsers) -> None:
    p = subparsers.add_parser("inspect", help="print what a .wvm model bundle holds (classes, spec, sizes, metadata)",
                              description="Read a .wvm bundle with torch.load(weights_only=True) and print its "
                                          "format, version, classes, feature spec, model name, the size of each "
                                          "state dict and its metadata. Builds no model.")
    p.add_argument("bundle", help="the .wvm file")
    p.add_argument("--json", action="store_true", help="print everything as one JSON object (with tensor shapes)")
    p.set_defaults(func=cmd_inspect)


def cmd_inspect(args: argparse.Namespace) -> int:
    info = inspect_bundle(args.bundle)
    print(json.dumps(info, indent=2) if args.json else format_bundle(info))
    return 0
