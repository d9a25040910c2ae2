"""The architecture as a test: which part may import which, lazy imports included.

Direction: commands -> runner -> train -> agent -> losses -> config -> names; train -> sink (inside
train); runner -> store (db) and studies; reports -> store. Every import counts: module level,
inside functions (lazy), under ``if TYPE_CHECKING``. A part may import only the parts listed for it
below, so no circle can form and nothing lazy runs back up.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "roboaux_lab"

# part -> the other parts its modules may import (directly)
LEAVES = {"names", "env_ids", "quiet", "version", "stacked"}
ALLOWED: dict[str, set[str]] = {
    "names": set(),
    "env_ids": set(),
    "quiet": set(),
    "version": set(),
    "stacked": set(),
    "registry": {"names"},
    "config": {"names"},
    "losses": {"stacked", "registry", "config", "names"},
    "agent": {"losses", "stacked", "registry", "config", "names", "env_ids", "quiet"},
    "train": {"agent", "losses", "stacked", "registry", "config", "names", "env_ids", "quiet"},
    "studies": {"config", "names", "env_ids"},
    "db": {"config", "names"},
    # sweeps: Optuna over the store; executors that train live in commands
    "tune": {"config", "names", "studies", "db"},
    "reports": {"db", "studies", "tune", "config", "names", "env_ids", "quiet", "version"},
    "runner": {
        "train",
        "agent",
        "losses",
        "stacked",
        "registry",
        "config",
        "names",
        "env_ids",
        "quiet",
        "studies",
        "db",
        "version",
    },
}
# the command layer sits above everything
ALLOWED["commands"] = set(ALLOWED) - {"commands"}

# third-party packages a part may not import at all
BANNED: dict[str, tuple[str, ...]] = {
    "names": ("torch", "gymnasium", "numpy", "sqlalchemy", "pandas", "typer", "rich"),
    "config": ("torch", "gymnasium", "numpy", "sqlalchemy", "pandas", "typer", "rich"),
    "registry": ("torch", "gymnasium", "numpy", "sqlalchemy", "pandas", "typer", "rich"),
    "env_ids": ("torch", "sqlalchemy", "pandas", "typer", "rich"),
    "studies": ("torch", "sqlalchemy", "pandas", "typer", "rich"),
    "losses": ("gymnasium", "sqlalchemy", "pandas", "typer", "rich"),
    "agent": ("sqlalchemy", "pandas", "typer", "rich"),
    # the trainer writes through the MetricSink protocol and knows no store
    "train": ("sqlalchemy", "pandas", "typer", "rich"),
    "db": ("torch", "gymnasium", "typer", "rich"),
    # reports read the store with pandas and never import torch
    "reports": ("torch", "typer"),
    "tune": ("torch", "gymnasium", "typer", "rich"),
    "runner": ("typer",),
}


def part_of(module: str) -> str | None:
    """The part a roboaux_lab module belongs to (None: not ours)."""
    parts = module.split(".")
    if parts[0] != "roboaux_lab":
        return None
    if len(parts) == 1:
        return "version"  # the package itself holds only __version__
    top = parts[1]
    if top in {"cli", "__main__", "errors", "commands"}:
        return "commands"
    return top


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import in the file: module level, in functions, under TYPE_CHECKING."""
    module = module_name(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this file's package
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.append((node.lineno, name))
            # `from roboaux_lab import agent` imports the part agent (`__version__` is no part)
            if name == "roboaux_lab":
                out += [(node.lineno, f"roboaux_lab.{a.name}") for a in node.names if _is_part(a.name)]
    return out


def _is_part(name: str) -> bool:
    return (PKG / name).is_dir() or (PKG / f"{name}.py").is_file()


def module_name(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> list[Path]:
    return sorted(PKG.rglob("*.py"))


def violations() -> list[str]:
    bad = []
    for path in _modules():
        rel = path.relative_to(PKG.parent)
        own = part_of(module_name(path))
        assert own is not None
        for line, name in imports_of(path):
            other = part_of(name)
            if other is None:
                top = name.split(".")[0]
                if top in BANNED.get(own, ()):
                    bad.append(f"{rel}:{line}: {own} imports {name}")
            elif other != own and other not in ALLOWED[own]:
                bad.append(f"{rel}:{line}: {own} imports {name} ({other})")
    return bad


def test_every_part_is_known() -> None:
    parts = {part_of(module_name(p)) for p in _modules()}
    assert parts <= set(ALLOWED), parts - set(ALLOWED)


def test_the_allowed_graph_has_no_circle() -> None:
    try:
        order = list(TopologicalSorter(ALLOWED).static_order())
    except CycleError as e:  # pragma: no cover - the failure this guards against
        pytest.fail(f"circle in the layering: {e.args[1]}")
    assert order.index("config") < order.index("losses") < order.index("agent") < order.index("train")
    assert order.index("train") < order.index("runner") < order.index("commands")
    assert order.index("db") < order.index("reports") and order.index("db") < order.index("runner")


def test_every_import_goes_down_the_layers() -> None:
    assert violations() == []


def test_the_walker_sees_lazy_and_relative_imports(tmp_path: Path) -> None:
    # the check above is only as good as the walker: a lazy import in a function body, one under
    # TYPE_CHECKING and a relative one are all reported
    code = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from roboaux_lab.runner import pool\n"
        "def f():\n    from roboaux_lab.commands import app\n    import torch\n"
        "from ..db import store\n"
    )
    fake = PKG / "studies" / "_probe_layering.py"
    fake.write_text(code)
    try:
        found = [v for v in violations() if "_probe_layering" in v]
    finally:
        fake.unlink()
    assert len(found) == 4, found


def _loads_torch(statement: str) -> bool:
    code = f"import sys; {statement}; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.strip() == "True"


@pytest.mark.parametrize(
    "statement",
    [
        "import roboaux_lab.config",
        "from roboaux_lab.config import make_config; make_config(overrides={'aux.losses': ['tc', 'caus']})",
        "import roboaux_lab.studies",
        "import roboaux_lab.reports",
        "import roboaux_lab.tune",
        "import roboaux_lab.cli",  # `roboaux report ...` and `roboaux db ...` must not pay for torch
    ],
)
def test_torch_is_not_imported_by(statement: str) -> None:
    assert not _loads_torch(statement)


def test_the_torch_probe_can_fail() -> None:
    assert _loads_torch("import roboaux_lab.agent.networks")
