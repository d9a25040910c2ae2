"""The names table: canonical names, aliases, the report groups, and that it needs no torch."""

from __future__ import annotations

import subprocess
import sys

import pytest

from roboaux_lab.names import AUX_LOSS_NAMES, NORM_ORDER, NORMALISER_NAMES, PRIORS, UnknownNameError


def test_groups_name_entries_of_the_tables() -> None:
    assert set(PRIORS) == set(AUX_LOSS_NAMES.names) - {"predict"}
    assert sorted(NORM_ORDER) == sorted(NORMALISER_NAMES.names)
    assert NORM_ORDER == ("none", "clip", "initial", "continuous")


def test_canonical_and_resolve() -> None:
    assert AUX_LOSS_NAMES.canonical("temporal_coherence") == "tc"
    assert AUX_LOSS_NAMES.canonical("tc") == "tc"
    assert NORMALISER_NAMES.canonical("cont_norm") == "continuous"
    assert AUX_LOSS_NAMES.resolve("prediction") == "predict"
    assert AUX_LOSS_NAMES.resolve("not-a-loss") == "not-a-loss"  # reports label what they cannot map
    assert "causality" in AUX_LOSS_NAMES and "caus" in AUX_LOSS_NAMES and 3 not in AUX_LOSS_NAMES
    assert AUX_LOSS_NAMES.aliases["repeatability"] == "repeat"


def test_unknown_name_lists_names_then_aliases() -> None:
    with pytest.raises(UnknownNameError) as info:
        NORMALISER_NAMES.canonical("bogus")
    assert str(info.value) == (
        "unknown normaliser 'bogus'; valid: clip, continuous, initial, none, "
        "clip_norm, cont_norm, init_norm, no_norm"
    )
    assert isinstance(info.value, KeyError)


def test_names_and_config_import_no_torch() -> None:
    code = (
        "import sys; from roboaux_lab.config import make_config; "
        "make_config(overrides={'aux.losses': ['temporal_coherence', 'prop', 'caus', 'repeat', 'predict'], "
        "'norm.name': 'init_norm'}); import roboaux_lab.names, roboaux_lab.reports.roles; "
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
