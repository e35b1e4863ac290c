"""Pack the robot bridge into one file, ``waveman-robot.pyz``, that any Python 3.8+ runs as it is.

``make bridge`` (or ``python -m waveman.robot.pack OUT.pyz`` from ``src/``) writes a zipapp
(:mod:`zipapp`, standard library) holding this package's sources and a two-line stand-in for
the ``waveman`` package, so nothing else of WaveMan (numpy, torch) is needed or imported. On
the robot: ``python3 waveman-robot.pyz --listen 0.0.0.0:9870 --key-file key --backend log``.

A zipapp rather than a second distribution: it is built from the very files the tests run,
has no metadata of its own to keep in step, and is installed by copying one file (no pip,
no network, no build tools on the robot).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import zipapp
from pathlib import Path

from .. import __version__

#: What ``python3 waveman-robot.pyz`` runs.
MAIN = "import sys\n\nfrom waveman.robot.cli import main\n\nsys.exit(main(prog=\"waveman-robot\"))\n"
#: The ``waveman`` package of the archive: only its version (the real one may import more some day).
STUB = '"""WaveMan\'s robot bridge, packed alone (waveman-robot.pyz)."""\n\n__version__ = "{version}"\n'


def build_zipapp(out: str | Path, interpreter: str = "/usr/bin/env python3") -> Path:
    """Write the bridge's zipapp to ``out``; returns its path.

    Parameters
    ----------
    out : the ``.pyz`` file to write (its folder is created).
    interpreter : the ``#!`` line, so that ``./waveman-robot.pyz`` runs on a Unix robot.
    """
    out = Path(out)
    if out.is_dir():
        raise ValueError(f"{out}: is a folder; give the .pyz file to write")
    package = Path(__file__).resolve().parent
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "waveman").mkdir()
        (root / "waveman" / "__init__.py").write_text(STUB.format(version=__version__), encoding="utf-8")
        shutil.copytree(package, root / "waveman" / "robot", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        (root / "__main__.py").write_text(MAIN, encoding="utf-8")
        out.parent.mkdir(parents=True, exist_ok=True)
        zipapp.create_archive(root, out, interpreter=interpreter, compressed=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m waveman.robot.pack", description=__doc__.splitlines()[0])
    p.add_argument("out", nargs="?", default="dist/waveman-robot.pyz", help="the .pyz to write")
    args = p.parse_args(argv)
    try:
        path = build_zipapp(args.out)
    except (ValueError, OSError) as exc:
        print(f"waveman-robot pack: error: {exc}", file=sys.stderr)
        return 2
    print(f"{path} ({path.stat().st_size} bytes): copy it to the robot and run python3 {path.name} --help")
    return 0


if __name__ == "__main__":
    sys.exit(main())
