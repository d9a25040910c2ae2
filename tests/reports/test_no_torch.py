"""The report generator reads the store with pandas and never imports torch (or the trainer)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import roboaux_lab.reports

REPORTS = Path(roboaux_lab.reports.__file__).parent
FORBIDDEN = ("torch", "roboaux_lab.agent", "roboaux_lab.losses", "roboaux_lab.train")


def test_no_module_imports_torch_or_the_trainer() -> None:
    bad = []
    for path in sorted(REPORTS.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            bad += [
                f"{path.name}: {n}" for n in names if any(n == f or n.startswith(f + ".") for f in FORBIDDEN)
            ]
    assert not bad


def test_drawing_a_figure_never_imports_torch(store_url: str, tmp_path: Path) -> None:
    code = f"""
import sys
from pathlib import Path
import roboaux_lab.reports, roboaux_lab.commands.report
from roboaux_lab.reports import make, index
make.figure("figure5", db={store_url!r}, out=Path({str(tmp_path)!r}))
make.figure("figure2", env="HalfCheetah-v5", out=Path({str(tmp_path)!r}))
make.score_stats(db={store_url!r}, reps=100, out=Path({str(tmp_path)!r}))
trainer = ("roboaux_lab.agent", "roboaux_lab.losses", "roboaux_lab.train")
bad = sorted(m for m in sys.modules if m == "torch" or m.startswith(trainer))
print("BAD", bad)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "BAD []" in done.stdout, done.stdout
    assert (tmp_path / "figure5.png").exists() and (tmp_path / "figure2.png").exists()
