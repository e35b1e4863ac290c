"""The shape of the package: arrows point one way, modules have one job, commands stay small."""

import ast
import io
from contextlib import redirect_stdout
from pathlib import Path

import pytest

from waveman import cli

SRC = Path(__file__).resolve().parents[1] / "src" / "waveman"
MAX_LINES = 500


def _modules() -> dict[str, Path]:
    out = {}
    for p in SRC.rglob("*.py"):
        parts = ["waveman", *p.relative_to(SRC).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _is_package(name: str, mods: dict[str, Path]) -> bool:
    return mods[name].name == "__init__.py"


def imports_of(name: str, mods: dict[str, Path]) -> set[str]:
    """The project modules ``name`` imports anywhere in its file (module level or inside functions),
    relative imports resolved; ``from pkg import x`` counts ``pkg.x`` when x is a module."""
    tree = ast.parse(mods[name].read_text())
    package = name if _is_package(name, mods) else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "waveman"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "waveman":
                continue
            subs = {f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in mods}
            found |= subs or {target}
            if subs and len(subs) < len(node.names):
                found.add(target)
    return {m for m in found if m in mods and m != name}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_among_the_modules():
    mods = _modules()
    graph = {m: imports_of(m, mods) for m in mods}
    assert graph["waveman.pipeline"] and "waveman.features.featurize" in graph["waveman.pipeline"]
    assert cycles(graph) == []


def test_the_deployable_bundle_does_not_import_training_or_evaluation():
    mods = _modules()
    graph = {m: imports_of(m, mods) for m in mods}
    reach, todo = set(), ["waveman.pipeline"]
    while todo:
        for w in graph[todo.pop()] - reach:
            reach.add(w)
            todo.append(w)
    assert not {m for m in reach if m.startswith(("waveman.train", "waveman.evaluate"))}


@pytest.mark.parametrize("name", sorted(_modules()))
def test_no_module_over_500_lines(name):
    n = len(_modules()[name].read_text().splitlines())
    assert n <= MAX_LINES, f"{name}: {n} lines"


def _options(argv: list[str]) -> list[str]:
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert cli.main([*argv, "--help"]) == 0
    parser = cli.build_parser()
    for word in argv:
        parser = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction").choices[word]
    assert parser.format_help() == buf.getvalue()
    return [s for a in parser._actions for s in a.option_strings if s.startswith("--") or len(a.option_strings) == 1]


def test_cross_distance_lists_at_most_15_options():
    opts = _options(["evaluate", "cross-distance"])
    assert "--recipe" in opts and "--config" in opts
    assert len(opts) <= 15, opts
