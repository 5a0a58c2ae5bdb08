"""logscan's import layers (docs/architecture.md, ``## Layers``): no circle, no upward arrow.

Every module under ``logscan/`` is parsed (``ast``, nothing imported) and every import in
it counts: module level, function level and ``TYPE_CHECKING`` blocks alike, absolute and
relative. A *unit* is the first name under ``logscan`` (``logs``, ``describe``,
``pipeline``, ...). The checks:

- no import circle between modules, and none between units;
- an arrow goes from a unit to its own layer or a lower one, never upward;
- the stages (``describe``, ``detectors``, ``llm``) never import each other;
- nothing in ``logscan/`` imports the sample-log generator (``logscan_samplegen``);
- every unit in the tree is in the table (a new one must be placed, not slip through).

The table names units that do not exist yet (the redesign of issue 15 adds them); a missing
unit is simply not checked.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "logscan"

#: Bottom to top. A unit may import its own layer and the layers below it.
LAYERS: tuple[tuple[str, frozenset[str]], ...] = (
    (
        "core",
        frozenset(
            {
                "errors",
                "records",
                "scores",
                "_io",
                "_lazy",
                "_threads",
                "versions",
                "_templates",
                "codec",
                "registry",
                "config_compat",
                "sections",
            }
        ),
    ),
    ("input", frozenset({"logs", "cache"})),
    ("stages", frozenset({"describe", "detectors", "llm"})),
    (
        "scan parts",
        frozenset(
            {
                "config",
                "config_checks",
                "coverage",
                "intervals",
                "fuse",
                "models",
                "review",
                "causes",
            }
        ),
    ),
    ("outputs", frozenset({"outputs", "evaluate", "search"})),
    ("scan", frozenset({"pipeline", "distributed", "clips", "reporting"})),
    ("entry", frozenset({"cli", "__main__", "__init__"})),
)

#: Units of one layer that must not import each other.
INDEPENDENT = frozenset({"describe", "detectors", "llm"})

#: Names any module may take from the package root (imported first by every submodule anyway).
ROOT_NAMES = frozenset({"__version__"})

#: Known violations, (importer unit, imported unit), each to be removed by the change named.
#: Empty: the last two (``llm -> config``, ``describe -> config``, plugins typing ``from_config``
#: with the config sections) went when the sections moved to ``logscan.sections`` (core). A new
#: entry needs a reason and the change that removes it; the checks below run against it.
KNOWN: frozenset[tuple[str, str]] = frozenset()


@dataclass(frozen=True)
class Arrow:
    source: str  # module, dotted
    target: str  # module, dotted
    line: int
    names: tuple[str, ...] = ()
    typing_only: bool = False  # inside ``if TYPE_CHECKING:``: never executed


def _typing_only_lines(tree: ast.AST) -> set[int]:
    """Line numbers of imports under ``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``)."""
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            test = node.test
            name = test.id if isinstance(test, ast.Name) else getattr(test, "attr", None)
            if name == "TYPE_CHECKING":
                for sub in node.body:
                    for inner in ast.walk(sub):
                        if isinstance(inner, (ast.Import, ast.ImportFrom)):
                            lines.add(inner.lineno)
    return lines


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def imports(module: str, path: Path, known: Mapping[str, Path]) -> list[Arrow]:
    """Every ``import``/``from ... import`` in ``path``, resolved to module names."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    typing_only = _typing_only_lines(tree)
    out: list[Arrow] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [Arrow(module, a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = tuple(a.name for a in node.names)
            # `from logscan.logs import sampling` imports the module logscan.logs.sampling
            subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in known]
            if subs:
                out += [Arrow(module, s, node.lineno) for s in subs]
                rest = tuple(n for n in names if f"{target}.{n}" not in known)
                if rest:
                    out.append(Arrow(module, target, node.lineno, rest))
            else:
                out.append(Arrow(module, target, node.lineno, names))
    return [
        Arrow(a.source, a.target, a.line, a.names, True) if a.line in typing_only else a
        for a in out
    ]


@cache
def internal_arrows() -> tuple[Arrow, ...]:
    known = modules()
    return tuple(
        a
        for m, p in known.items()
        for a in imports(m, p, known)
        if a.target == "logscan" or a.target.startswith("logscan.")
    )


def cycles(edges: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return sorted(out)


def layer_of(u: str) -> int:
    for k, (_, units) in enumerate(LAYERS):
        if u in units:
            return k
    raise KeyError(u)


def _arrow_is_root_name(a: Arrow) -> bool:
    return a.target == "logscan" and bool(a.names) and set(a.names) <= ROOT_NAMES


def unit_arrows() -> dict[tuple[str, str], list[Arrow]]:
    out: dict[tuple[str, str], list[Arrow]] = defaultdict(list)
    for a in internal_arrows():
        if _arrow_is_root_name(a):
            continue
        s, t = unit(a.source), unit(a.target)
        if s != t:
            out[(s, t)].append(a)
    return out


def _where(arrows: list[Arrow]) -> str:
    return ", ".join(f"{a.source}:{a.line} -> {a.target}" for a in arrows[:3])


# ----------------------------------------------------------------- the checks


def test_every_unit_in_the_tree_has_a_layer() -> None:
    placed = {u for _, units in LAYERS for u in units}
    missing = sorted({unit(m) for m in modules()} - placed)
    assert not missing, f"place these in LAYERS (and docs/architecture.md ## Layers): {missing}"


def test_no_import_circle_between_modules() -> None:
    edges: dict[str, set[str]] = defaultdict(set)
    known = modules()
    for a in internal_arrows():
        if a.target in known and a.target != a.source and not _arrow_is_root_name(a):
            if (unit(a.source), unit(a.target)) in KNOWN:
                continue
            edges[a.source].add(a.target)
    found = cycles(edges)
    assert not found, f"import circles: {found}"


def test_no_import_circle_between_units() -> None:
    edges: dict[str, set[str]] = defaultdict(set)
    for s, t in unit_arrows():
        if (s, t) not in KNOWN:
            edges[s].add(t)
    found = cycles(edges)
    assert not found, f"import circles: {found}"


def test_no_arrow_from_a_lower_layer_to_a_higher_one() -> None:
    bad = [
        f"{s} ({LAYERS[layer_of(s)][0]}) -> {t} ({LAYERS[layer_of(t)][0]}): {_where(arrows)}"
        for (s, t), arrows in sorted(unit_arrows().items())
        if layer_of(t) > layer_of(s) and (s, t) not in KNOWN
    ]
    assert not bad, "\n".join(bad)


def test_stages_never_import_each_other() -> None:
    bad = [
        f"{s} -> {t}: {_where(arrows)}"
        for (s, t), arrows in sorted(unit_arrows().items())
        if s in INDEPENDENT and t in INDEPENDENT
    ]
    assert not bad, "\n".join(bad)


def test_only_the_version_comes_from_the_package_root() -> None:
    # the root is the facade (top layer); `import logscan` stays cheap: no eager imports
    bad = [
        f"{a.source}:{a.line} takes {list(a.names) or 'the package'} from logscan"
        for a in internal_arrows()
        if a.target == "logscan" and unit(a.source) != "__init__" and not _arrow_is_root_name(a)
    ]
    assert not bad, "\n".join(bad)


def test_nothing_in_the_package_imports_the_sample_generator() -> None:
    known = modules()
    bad = [
        f"{a.source}:{a.line}"
        for m, p in known.items()
        for a in imports(m, p, known)
        if a.target.split(".")[0] == "logscan_samplegen"
    ]
    assert not bad, "\n".join(bad)


def test_known_exceptions_are_still_real() -> None:
    # an exception that no longer happens must leave the list (so the list only shrinks)
    present = set(unit_arrows())
    assert sorted(KNOWN - present) == []


# ----------------------------------------------------------------- the checker itself


def _check(tmp_path: Path, files: dict[str, str]) -> list[Arrow]:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return [a for rel in files for a in _imports_under(tmp_path, rel)]


def _imports_under(root: Path, rel: str) -> list[Arrow]:
    path = root / rel
    parts = list(Path(rel).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    module = ".".join(parts)
    known = {
        ".".join(
            q.relative_to(root).with_suffix("").parts[:-1]
            if q.name == "__init__.py"
            else q.relative_to(root).with_suffix("").parts
        ): q
        for q in root.rglob("*.py")
    }
    return imports(module, path, known)


def test_checker_sees_function_level_relative_and_type_checking_imports(tmp_path: Path) -> None:
    arrows = _check(
        tmp_path,
        {
            "logscan/__init__.py": "",
            "logscan/logs/__init__.py": "",
            "logscan/logs/sampling.py": "",
            "logscan/logs/reader.py": (
                "from typing import TYPE_CHECKING\n"
                "from . import sampling\n"
                "if TYPE_CHECKING:\n    from logscan.cli import app\n"
                "def f():\n    from ..pipeline import scan\n    import logscan.outputs.html\n"
            ),
        },
    )
    got = {(a.source, a.target) for a in arrows}
    assert ("logscan.logs.reader", "logscan.logs.sampling") in got
    assert ("logscan.logs.reader", "logscan.cli") in got
    assert ("logscan.logs.reader", "logscan.pipeline") in got
    assert ("logscan.logs.reader", "logscan.outputs.html") in got


def test_a_typing_only_upward_import_is_an_upward_arrow(tmp_path: Path) -> None:
    # what KNOWN held: a plugin typing ``from_config`` with a higher layer's class
    arrows = _check(
        tmp_path,
        {
            "logscan/__init__.py": "",
            "logscan/config.py": "",
            "logscan/llm/__init__.py": "",
            "logscan/llm/base.py": (
                "from typing import TYPE_CHECKING\n"
                "if TYPE_CHECKING:\n    from logscan.config import LLMConfig\n"
            ),
        },
    )
    (arrow,) = [a for a in arrows if a.target.startswith("logscan.")]
    assert (arrow.target, arrow.typing_only) == ("logscan.config", True)
    assert layer_of(unit(arrow.target)) > layer_of(unit(arrow.source))


def test_cycle_finder_reports_circles_and_nothing_else() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set(), "c": {"b"}}) == []


@pytest.mark.parametrize(
    ("source", "target", "upward"), [("logs", "cli", True), ("cli", "logs", False)]
)
def test_layer_order_is_bottom_to_top(source: str, target: str, upward: bool) -> None:
    assert (layer_of(target) > layer_of(source)) is upward


#: A module a newcomer must read whole stays readable. 450 lines is where to look for a
#: seam (a second responsibility), not a limit to cut a class in half at
#: (docs/architecture.md); past this many, a module has surely grown two.
MODULE_LINES = 600


def test_no_module_over_the_line_limit() -> None:
    big = {
        m: n
        for m, p in modules().items()
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MODULE_LINES
    }
    assert not big, f"modules over {MODULE_LINES} lines: {big}"
