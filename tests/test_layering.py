"""The architecture as a test: which part may import which (module-level imports only)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "roboaux_lab"
# part -> prefixes its modules may not import at module level
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "losses": (
        "gymnasium",
        "roboaux_lab.agent",
        "roboaux_lab.train",
        "roboaux_lab.db",
        "roboaux_lab.runner",
        "roboaux_lab.studies",
        "roboaux_lab.reports",
    ),
    "agent": (
        "roboaux_lab.train",
        "roboaux_lab.db",
        "roboaux_lab.runner",
        "roboaux_lab.studies",
        "roboaux_lab.reports",
    ),
    # the trainer writes through the MetricSink protocol and knows no store or runner
    "train": (
        "roboaux_lab.db",
        "roboaux_lab.runner",
        "roboaux_lab.studies",
        "roboaux_lab.reports",
        "sqlalchemy",
    ),
    "db": (
        "torch",
        "gymnasium",
        "roboaux_lab.agent",
        "roboaux_lab.losses",
        "roboaux_lab.train",
        "roboaux_lab.runner",
        "roboaux_lab.studies",
        "roboaux_lab.reports",
    ),
    # reports read the store with pandas and never import torch
    "reports": (
        "torch",
        "roboaux_lab.agent",
        "roboaux_lab.losses",
        "roboaux_lab.train",
        "roboaux_lab.runner",
    ),
}
STDLIB_ONLY = (
    *(f"config/{p.name}" for p in sorted((PKG / "config").glob("*.py"))),
    "names.py",
    "registry.py",
)
STDLIB_PLUS = ("roboaux_lab.config", "roboaux_lab.names")  # each other, and the names table


def module_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in tree.body:  # module level: lazy imports inside functions are allowed
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def _files(part: str) -> list[Path]:
    base = PKG / part
    return sorted(base.rglob("*.py")) if base.is_dir() else []


@pytest.mark.parametrize("part", sorted(FORBIDDEN))
def test_part_imports_only_what_it_may(part: str) -> None:
    bad = [
        (str(f.relative_to(PKG)), m)
        for f in _files(part)
        for m in sorted(module_imports(f))
        if m.startswith(FORBIDDEN[part])
    ]
    assert not bad


@pytest.mark.parametrize("name", STDLIB_ONLY)
def test_config_and_registry_are_stdlib_only(name: str) -> None:
    imports = module_imports(PKG / name)
    assert all(
        m.split(".")[0] in {"__future__", "collections", "dataclasses", "hashlib", "json", "math", "typing"}
        or m.startswith(STDLIB_PLUS)
        for m in imports
    ), imports


def test_the_trainer_is_really_checked() -> None:
    assert len(_files("train")) >= 3 and len(_files("losses")) >= 5


def test_the_cli_loads_without_torch() -> None:
    # `roboaux report ...` and `roboaux db ...` must not pay for (or need) torch
    import subprocess
    import sys

    code = "import sys, roboaux_lab.cli; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
