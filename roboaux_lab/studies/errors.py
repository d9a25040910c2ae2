"""The study layer's error: a bad study file or command-line override."""

from __future__ import annotations


class StudyError(ValueError):
    """A study file (or a ``--env``/``--seeds``/``--budget`` override) that cannot run.

    The message names the file, the field and the valid choices, e.g.
    ``studies/x.toml: arms[2].overrides: unknown config key 'aux.lossez'; valid: aux.losses, ...``.
    """
