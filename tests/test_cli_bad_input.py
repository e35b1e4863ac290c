"""Every ``waveman`` subcommand, given bad input, says so in one line and exits 2 (never a traceback).

The table below holds the bad inputs: missing and unreadable paths, a folder where a file is
expected, out-of-range indices, files of the wrong kind and bad TOML. The subcommands are read
from the parser itself, so a new subcommand without a row here fails
:func:`test_every_subcommand_has_a_bad_input_case`. The cases run in-process through
``waveman.cli.main`` (fast); :func:`test_real_entry_points` runs two through ``waveman`` and
``python -m waveman``.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import waveman
from waveman.cli import build_parser, main
from waveman.io.dataset import Sample, write_dataset
from waveman.radar.pointcloud import PointCloud

BUNDLE = Path(waveman.__file__).parent / "assets" / "default.wvm"
#: The tiny dataset of the cases holds this many samples.
TINY_SAMPLES = 3


# (argv with @ standing for the folder of the fixture files, a word the message must contain)
CASES = [
    # radar-demo, radar-info
    ("radar-demo --out @text.txt", "is a file"),
    ("radar-demo --preset nope --out @out/radar", "invalid choice"),
    ("radar-info --preset nope", "invalid choice"),
    # simulate
    ("simulate --preset tiny --out @dir", "is a folder"),
    ("simulate --config @missing.toml --out @x.h5", "missing.toml: no such file"),
    ("simulate --config @dir --out @x.h5", "Is a directory"),
    ("simulate --config @not_toml.toml --out @x.h5", "not valid TOML"),
    ("simulate --config @unknown_key.toml --out @x.h5", "nonsense_key"),
    ("simulate --config @scenario_wrong_type.toml --out @x.h5", "lead_s"),
    ("simulate --preset tiny --out @x.h5 --workers 0", "--workers"),
    # show
    ("show @tiny.h5 --index 9999 --out @x.png", f"holds {TINY_SAMPLES} samples"),
    ("show @tiny.h5:9999 --out @x.png", f"holds {TINY_SAMPLES} samples"),
    ("show @tiny.h5 --index -1 --out @x.png", "out of range"),
    ("show @tiny.h5 --index x --out @x.png", "invalid int value"),
    ("show @missing.h5 --out @x.png", "missing.h5"),
    ("show @text.txt/x.h5 --out @x.png", "x.h5"),
    ("show @text.txt --out @x.png", "not a readable HDF5"),
    ("show @bundle.wvm --out @x.png", "not a readable HDF5"),
    ("show @dir --out @x.png", "dir"),
    ("show @tiny.h5 --out @dir", "is a folder"),
    ("show @tiny.h5 --select nokey=1 --out @x.png", "no meta column 'nokey'"),
    ("show @tiny.h5 --select position=P9 --out @x.png", "no sample"),
    ("show @tiny.h5", "--out"),
    # import mhomeges
    ("import mhomeges @dir --out @out/m.h5", "no mHomeGes recordings"),
    # features
    ("features --data @missing.h5 --out @out/f", "missing.h5"),
    ("features --data @text.txt --out @out/f", "not a readable HDF5"),
    ("features --data @tiny.h5 --align @not_toml.toml --out @out/f", "not valid TOML"),
    ("features --mhomeges @text.txt --out @out/f", "not a folder"),
    # train, export
    ("train --data @missing.h5 --out @out/t", "missing.h5"),
    ("train --data @bundle.wvm --out @out/t", "not a readable HDF5"),
    ("train --data @tiny.h5 --train-positions P9 --out @out/t", "P9"),
    ("export @missing.wvm --onnx @out/x.onnx", "missing.wvm"),
    pytest.param("export @text.txt --onnx @out/x.onnx", "text.txt"),
    pytest.param("export @tiny.h5 --onnx @out/x.onnx", "tiny.h5"),
    ("export @bundle.wvm --onnx @dir", "dir"),
    # inspect
    ("inspect @missing.wvm", "missing.wvm"),
    ("inspect @dir", "is a folder"),
    ("inspect @tiny.h5", "not a WaveMan model bundle"),
    pytest.param("inspect @text.txt", "text.txt"),
    # evaluate
    ("evaluate cross-position --data @missing.h5 --out @out/e", "missing.h5"),
    ("evaluate cross-position --data @bundle.wvm --out @out/e", "not a readable HDF5"),
    ("evaluate cross-position --config @unknown_key.toml --data @tiny.h5 --out @out/e", "nonsense_key"),
    ("evaluate cross-position --config @not_toml.toml --data @tiny.h5 --out @out/e", "not valid TOML"),
    ("evaluate cross-distance --data @missing --out @out/e2", "missing"),
    ("evaluate cross-distance --data @text.txt --out @out/e2", "text.txt"),
    ("evaluate cross-distance --config @unknown_key.toml --data @dir --out @out/e2", "nonsense_key"),
    ("evaluate recordings --model @bundle.wvm --data @dir --out @out/er", "no mHomeGes recordings"),
    ("calibrate --data @missing_folder --out @out/cal", "missing_folder"),
    # serve: the source path is checked first, before the key and the model
    ("serve --source replay:@missing.h5", "missing.h5"),
    ("serve --source replay:@text.txt", "not a readable HDF5"),
    ("serve --source replay:@dir --insecure", "dir"),
    ("serve --source tlv:@tiny.h5 --insecure --fast", "not a TLV capture"),
    ("serve --source sim:@not_toml.toml --insecure --fast", "not valid TOML"),
    ("serve --source nope:x", "SCHEME"),
    ("serve --source replay:@tiny.h5 --key-file @missing.key", "missing.key"),
    ("serve --source replay:@tiny.h5 --key-file @dir", "dir"),
    ("serve --source replay:@tiny.h5 --udp nonsense --insecure", "HOST:PORT"),
    ("train --data @tiny.h5 --out @out/t --anchors -1", "--anchors: give a number of rows >= 0"),
    ("serve --source replay:@tiny.h5 --insecure --fast --adapt online", "reads absolute inputs"),
    # enroll
    ("enroll --model @bundle.wvm --data @missing.h5 --out @x.wvm", "missing.h5"),
    ("enroll --model @bundle.wvm --data @tiny.h5 --out @dir", "is a folder"),
    ("serve --source replay:@tiny.h5 --insecure --fast --model nobundle", "nobundle"),
    ("serve --source replay:@tiny.h5 --segment @unknown_key.toml --insecure", "nonsense_key"),
    ("serve --source replay:@tiny.h5 --segment @segment_wrong_type.toml --insecure", "min_length_s"),
    ("serve --source replay:@tiny.h5 --segment @not_toml.toml --insecure", "not valid TOML"),
    ("serve --source replay:@tiny.h5 --drop-frames 2 --insecure", "drop"),
    ("serve --source replay:@tiny.h5 --threads 0 --insecure", "--threads"),
    ("serve --source replay:@tiny.h5 --model @missing.wvm --insecure --fast", "missing.wvm"),
    pytest.param("serve --source replay:@tiny.h5 --model @text.txt --insecure --fast", "text.txt"),
    pytest.param("serve --source replay:@tiny.h5 --model @tiny.h5 --insecure --fast", "tiny.h5"),
    # demo
    ("demo --script @missing.toml --out @out/d", "missing.toml"),
    ("demo --script @not_toml.toml --out @out/d", "not valid TOML"),
    ("demo --script @unknown_key.toml --out @out/d", "nonsense_key"),
    ("demo --out @text.txt", "is a file"),
    pytest.param("demo --model @text.txt --out @out/d", "text.txt"),
    # robot (--duration-s bounds a case that would otherwise listen)
    ("robot --key-file @missing.key --duration-s 1", "missing.key"),
    ("robot --listen nonsense --insecure --duration-s 1", "HOST:PORT"),
    ("robot --behaviours @missing.toml --insecure --duration-s 1", "missing.toml"),
    ("robot --behaviours @dir --insecure --duration-s 1", "dir"),
    ("robot --behaviours @not_toml.toml --insecure --duration-s 1", "not valid TOML"),
    ("robot --behaviours @unknown_key.toml --insecure --duration-s 1", "nonsense_key"),
    pytest.param("robot --behaviours @missing.toml --duration-s 1", "missing.toml"),
    # robot-sim (a fake G1 on DDS)
    ("robot-sim --dds --domain 999 --duration-s 1", "--domain 999"),
    ("robot-sim --dds --domain x", "invalid int value"),
    # dashboard, collect
    ("dashboard --source replay:@missing.h5", "missing.h5"),
    ("dashboard --source replay:@text.txt", "not a readable HDF5"),
    ("dashboard --source replay:@tiny.h5 --adapt online", "reads absolute inputs"),
    pytest.param("dashboard --source replay:@tiny.h5 --model @text.txt", "text.txt"),
    ("collect --source replay:@missing.h5 --out @c.h5", "missing.h5"),
    ("collect --source replay:@tiny.h5 --out @dir", "dir"),
    ("collect --source replay:@tiny.h5 --out @text.txt --yes", "text.txt"),
]

#: Unreadable files (mode 000) can only be tested by a user whom permissions bind.
UNREADABLE = [
    ("simulate --config @unreadable.toml --out @x.h5", "unreadable.toml"),
    ("show @unreadable.h5 --out @x.png", "unreadable.h5"),
    ("serve --source replay:@unreadable.h5 --insecure", "unreadable.h5"),
    ("robot --behaviours @unreadable.toml --insecure --duration-s 1", "unreadable.toml"),
]


def _frames(rng: np.random.Generator, n: int = 6, points: int = 4) -> list[PointCloud]:
    out = []
    for i in range(n):
        x = rng.normal(0.0, 0.1, points)
        out.append(PointCloud.from_xyz(x, 2.0 + x, x, np.zeros(points), np.ones(points), frame_index=i,
                                       timestamp=0.05 * i))
    return out


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    """The folder of the cases' files: a tiny dataset, a bundle, a text file, a folder, bad TOML."""
    d = tmp_path_factory.mktemp("bad_input")
    rng = np.random.default_rng(0)
    write_dataset(d / "tiny.h5", [Sample(_frames(rng), {"gesture": "wave", "label": "wave", "position": "P1"})
                                  for _ in range(TINY_SAMPLES)], radar_config={"frame_period_s": 0.05})
    shutil.copyfile(BUNDLE, d / "bundle.wvm")
    (d / "text.txt").write_text("hello\n")  # torch's weights-only unpickler fails on it with a KeyError
    (d / "dir").mkdir()
    (d / "out").mkdir()
    (d / "not_toml.toml").write_text("this is = not [toml\n")
    (d / "unknown_key.toml").write_text("nonsense_key = 3\n")
    (d / "scenario_wrong_type.toml").write_text('lead_s = "long"\n')
    (d / "segment_wrong_type.toml").write_text('min_length_s = "short"\n')
    for name in ("unreadable.toml", "unreadable.h5"):
        shutil.copyfile(d / ("unknown_key.toml" if name.endswith(".toml") else "tiny.h5"), d / name)
        (d / name).chmod(0)
    return d


class _Hung(BaseException):
    """Raised by the alarm when a case runs on: not an error class the CLI could catch."""


@pytest.fixture(autouse=True)
def _bounded(monkeypatch):
    """A case that does not fail fast is a failure, not a hung test run; no key in the environment."""
    monkeypatch.delenv("WAVEMAN_KEY", raising=False)

    def hung(signum, frame):
        raise _Hung("the command did not refuse its bad input within 120 s")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(120)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


def _argv(case: str, files: Path) -> list[str]:
    return shlex.split(case.replace("@", f"{files}{os.sep}"))


def _command(argv: list[str]) -> str:
    """The subcommand's full name: its leading words that name parsers (``evaluate cross-position``)."""
    names, parser = [], build_parser()
    for word in argv:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs or word not in subs[0].choices:
            break
        names.append(word)
        parser = subs[0].choices[word]
    return " ".join(names)


def _check(err: str, command: str, word: str) -> None:
    lines = err.strip("\n").splitlines()
    assert "Traceback" not in err, err
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}:\n{err}"
    assert lines[0].startswith(f"waveman {command}: error: "), lines[0]
    assert word in lines[0], f"{word!r} not in {lines[0]!r}"
    assert not re.search(r"weights_only.{0,40}False", lines[0]), lines[0]  # never PyTorch's unsafe advice


def _leaf_commands(parser: argparse.ArgumentParser, prefix: str = "") -> list[str]:
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out += _leaf_commands(sub, f"{prefix}{name} ") or [f"{prefix}{name}"]
    return out


def test_every_subcommand_has_a_bad_input_case():
    commands = _leaf_commands(build_parser())
    assert len(commands) >= 14 and "evaluate cross-position" in commands
    covered = {_command(shlex.split(c.values[0] if hasattr(c, "values") else c[0])) for c in CASES}
    missing = sorted(set(commands) - covered)
    assert not missing, f"subcommands without a bad-input case in CASES: {missing}"


@pytest.mark.parametrize("case, word", CASES)
def test_bad_input(case, word, files, capsys):
    argv = _argv(case, files)
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, f"exit status {rc}; stderr:\n{err}"
    _check(err, _command(argv), word)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root reads files of mode 000")
@pytest.mark.parametrize("case, word", UNREADABLE)
def test_unreadable_path(case, word, files, capsys):
    argv = _argv(case, files)
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, f"exit status {rc}; stderr:\n{err}"
    _check(err, _command(argv), word)


def test_simulate_refuses_an_existing_folder_before_simulating(files, capsys):
    """The folder is refused at once: no shards folder is left beside it."""
    target = files / "out" / "existing"
    target.mkdir()
    assert main(["simulate", "--preset", "paper", "--out", str(target)]) == 2
    assert not (files / "out" / "existing.parts").exists()
    _check(capsys.readouterr().err, "simulate", "is a folder")


def test_serve_reports_a_bad_source_before_a_missing_key(files, capsys):
    """Without a key and with a mistyped source, the source is the one line the user sees."""
    assert main(["serve", "--source", f"replay:{files / 'tpyo.h5'}"]) == 2
    err = capsys.readouterr().err
    _check(err, "serve", "tpyo.h5")
    assert "key" not in err


def test_export_refuses_a_folder_before_exporting(files):
    """Run for real (warnings are not captured): the one error line is all that reaches stderr."""
    proc = subprocess.run([sys.executable, "-m", "waveman", "export", str(files / "bundle.wvm"), "--onnx",
                           str(files / "dir")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    _check(proc.stderr, "export", "dir")


@pytest.mark.parametrize("entry", ["waveman", "python -m waveman"])
def test_real_entry_points(entry, files):
    """The installed command and ``python -m waveman`` give the same one line and status 2."""
    if entry == "waveman":
        exe = Path(sys.executable).with_name("waveman")
        if not exe.exists():
            pytest.skip("the waveman console script is not installed beside this interpreter")
        head = [str(exe)]
    else:
        head = [sys.executable, "-m", "waveman"]
    env = {k: v for k, v in os.environ.items() if k != "WAVEMAN_KEY"}
    for case, word, command in [("show @tiny.h5 --index 9999 --out @x.png", "9999", "show"),
                                ("serve --source replay:@missing.h5", "missing.h5", "serve")]:
        proc = subprocess.run(head + _argv(case, files), capture_output=True, text=True, timeout=120, env=env)
        assert proc.returncode == 2, proc.stderr
        _check(proc.stderr, command, word)
