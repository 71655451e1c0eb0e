"""The house rules: which package may import which (README, Layout).

Every ``import`` statement of the production code is read from the source (function-level
imports too), so a rule broken anywhere fails here, not only on the import graph of a run.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# What each layer may import from this project; anything not listed is refused. Upward it
# reads: app > link, sim > mission > core; the SITL sits beside the app and uses the core,
# the boat models and the two shared edge helpers.
ALLOWED: dict[str, tuple[str, ...]] = {
    "companion.core": ("companion.core",),
    "companion.mission": ("companion.core", "companion.mission"),
    "companion.sim": ("companion.core", "companion.mission", "companion.sim"),
    "companion.link": ("companion.core", "companion.mission", "companion.link"),
    "companion.app": ("companion",),
    "companion.argtypes": (),
    "companion.__main__": ("companion.app",),
    "companion": ("companion",),  # the package's own __init__ (the version)
    "sitl": ("companion.core", "companion.sim", "companion.mission", "companion.link.urls",
             "companion.link.signing", "companion.link.px4_modes", "companion.argtypes", "sitl"),
}
# The pure core does no I/O and knows no MAVLink: none of these, even lazily.
IO_MODULES = ("asyncio", "csv", "io", "json", "mavsdk", "matplotlib", "os", "pathlib", "pymavlink",
              "selectors", "serial", "shutil", "signal", "socket", "subprocess", "sys", "tempfile",
              "threading", "time", "yaml")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}:{node.lineno}: use absolute imports"
            found.append((node.lineno, node.module or ""))
    return found


def _layer(module: str) -> str:
    best = max((key for key in ALLOWED if module == key or module.startswith(key + ".")),
               key=len)
    return best


def _within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


PRODUCTION = sorted(p for pkg in ("companion", "sitl") for p in (ROOT / pkg).rglob("*.py"))


def test_the_production_code_is_where_the_rules_expect_it():
    modules = {_module_name(p) for p in PRODUCTION}
    assert {"companion.core.law", "companion.link.base", "companion.app.loop",
            "companion.sim.simulate", "sitl.net.server"} <= modules
    assert all(_layer(m) for m in modules)


@pytest.mark.parametrize("path", PRODUCTION, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_follow_the_layers(path: Path):
    module = _module_name(path)
    allowed = ALLOWED[_layer(module)]
    broken = [f"{path.relative_to(ROOT)}:{line}: {module} imports {name}"
              for line, name in _imports(path)
              if _within(name, ("companion", "sitl", "tests", "scripts"))
              and not _within(name, allowed)]
    assert not broken, "\n".join(broken)


@pytest.mark.parametrize("path", sorted((ROOT / "companion" / "core").rglob("*.py")),
                         ids=lambda p: p.name)
def test_the_core_does_no_io(path: Path):
    io = [f"{path.name}:{line}: {name}" for line, name in _imports(path)
          if name.split(".")[0] in IO_MODULES]
    assert not io, "\n".join(io)


def test_the_checker_catches_a_broken_rule(tmp_path: Path):
    """The rules above would fail on the imports they forbid."""
    assert not _within("sitl.net.server", ALLOWED["companion.app"])
    assert not _within("companion.link.base", ALLOWED["companion.core"])
    assert not _within("companion.app.loop", ALLOWED["companion.link"])
    assert not _within("companion.app.argtypes", ALLOWED["sitl"])
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from sitl.net import server\n    import tests.e2e\n")
    assert [name for _, name in _imports(bad)] == ["sitl.net", "tests.e2e"]
