"""The docs as a user's manual: current reference pages, short pages, no notebook traces, no dead links."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
GENERATOR = DOCS / "reference" / "generate.py"
MAX_LINES = 400

#: What a notebook leaves in a page: issue numbers, run dates, paths of one machine.
NOTEBOOK = re.compile(r"\bissue [0-9]+\b|20[0-9]{2}-[01][0-9]-[0-3][0-9]|/shared/data/|/tmp/|/work/")
#: A line naming the commit a figure was measured at may carry its date.
COMMIT_STAMP = re.compile(r"git [0-9a-f]{7}")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def _pages(include_reference: bool = True) -> list[Path]:
    pages = sorted(DOCS.glob("*.md")) + sorted(DOCS.glob("*/*.md"))
    return [p for p in pages if include_reference or p.parent.name != "reference"]


def _load_generator():
    spec = importlib.util.spec_from_file_location("docs_reference_generate", GENERATOR)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_reference_pages_are_current():
    run = subprocess.run([sys.executable, str(GENERATOR), "--check"], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr


def test_check_names_a_stale_page(tmp_path, monkeypatch, capsys):
    gen = _load_generator()
    monkeypatch.setattr(gen, "HERE", tmp_path)
    assert gen.main([]) == 0
    assert sorted(p.name for p in tmp_path.glob("*.md")) == sorted(gen.PAGES)
    assert gen.main(["--check"]) == 0
    page = tmp_path / "config.md"
    page.write_text(page.read_text(encoding="utf-8") + "A line edited by hand.\n", encoding="utf-8")
    (tmp_path / "protocol.md").unlink()
    capsys.readouterr()
    assert gen.main(["--check"]) == 1
    err = capsys.readouterr().err
    assert "docs/reference/config.md is stale" in err and "docs/reference/protocol.md is stale" in err
    assert "cli.md" not in err


def test_reference_pages_hold_the_code():
    gen = _load_generator()
    cli, config, protocol = gen.cli_page(), gen.config_page(), gen.protocol_page()
    for command in ("## waveman simulate", "## waveman train", "## waveman evaluate cross-distance", "## waveman serve"):
        assert command in cli
    for name in gen.CONFIGS:
        assert f"`{name}`" in config
    assert "| `start_frequency_hz` | `float` | `60500000000.0` |" in config
    from waveman.robot import protocol as wire
    assert f"| `MAX_DATAGRAM_BYTES` | `{wire.MAX_DATAGRAM_BYTES}` |" in protocol
    assert "- `bad_signature`" in protocol and "- `replayed`" in protocol


@pytest.mark.parametrize("page", sorted(DOCS.glob("*.md")), ids=lambda p: p.name)
def test_top_level_pages_are_short(page):
    n = len(page.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_LINES, f"{page.name}: {n} lines; split it or move generated text under docs/reference/"


def test_no_notebook_traces():
    found = []
    for page in _pages(include_reference=False):
        for number, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
            if NOTEBOOK.search(line) and not COMMIT_STAMP.search(line):
                found.append(f"{page.relative_to(ROOT)}:{number}: {line.strip()[:100]}")
    assert not found, "\n".join(found)


def test_notebook_pattern_finds_what_it_should():
    for line in ("see issue 6", "measured 2026-12-14", "--data /work/shared/data/mhomeges", "cat /tmp/x"):
        assert NOTEBOOK.search(line), line
    for line in ("the issue's protocol", "x = 2026", "data/mhomeges", "tissue 3"):
        assert not NOTEBOOK.search(line), line


def test_relative_links_point_at_files():
    dead = []
    for page in _pages() + [ROOT / "README.md"]:
        text = FENCE.sub("", page.read_text(encoding="utf-8"))
        for target in LINK.findall(text):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue  # a URL or an anchor of the same page
            path = (page.parent / target.split("#", 1)[0]).resolve()
            if not path.exists():
                dead.append(f"{page.relative_to(ROOT)}: {target}")
    assert not dead, "\n".join(dead)
