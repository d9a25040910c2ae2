"""Studies: the thesis' experiments as declared grids (``studies/*.toml``), validated and expanded.

See docs/studies.md. :func:`load_study` reads and validates a file into a :class:`StudySpec`;
:func:`expand` turns it into :class:`JobSpec` s in a stable order (env, then arm, then seed).
"""

from __future__ import annotations

from roboaux_lab.studies.cost import Cost, estimate
from roboaux_lab.studies.errors import StudyError
from roboaux_lab.studies.expand import JobSpec, cells, expand
from roboaux_lab.studies.overriding import with_overrides
from roboaux_lab.studies.spec import (
    Arm,
    StudySpec,
    load_study,
    parse_study,
    resolve_study,
    study_files,
)
from roboaux_lab.studies.store_names import StoreName, parse_store_name, run_flags
from roboaux_lab.studies.validate import parse_seed_text

__all__ = [
    "Arm",
    "Cost",
    "JobSpec",
    "StoreName",
    "StudyError",
    "StudySpec",
    "cells",
    "estimate",
    "expand",
    "load_study",
    "parse_seed_text",
    "parse_store_name",
    "parse_study",
    "resolve_study",
    "run_flags",
    "study_files",
    "with_overrides",
]
