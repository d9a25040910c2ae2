"""A normaliser that cannot act on a config is ``none`` (``config.canonical_names``), and each such
canonicalisation is an exact no-op: trained for 2 smoke epochs, the config as asked (built without
canonicalising) gives the ``none`` job's curves bit for bit."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import pytest

from roboaux_lab.config import RunConfig, make_config
from roboaux_lab.losses.normalisers.initial import InitialNorm
from roboaux_lab.train.loop import train_pack
from roboaux_lab.train.sink import MemorySink


def smoke(**overrides: Any) -> RunConfig:
    flat = {k.replace("__", "."): v for k, v in overrides.items()}
    return make_config(
        budget="smoke", epochs=2, overrides={"env.id": "Pendulum-v1", "aux.losses": [], **flat}
    )


def curves(cfg: RunConfig) -> str:
    """Every epoch's metrics but the wall-clock ones, as text (NaN compares equal to NaN)."""
    sink = MemorySink()
    train_pack([cfg], sink)
    rows = [
        (epoch, sorted((k, v) for k, v in m.items() if not k.startswith(("perf/", "total/duration"))))
        for _, epoch, m in sink.epochs
    ]
    assert len(rows) == 2
    return repr(rows)


@pytest.fixture(scope="module")
def none_curves() -> str:
    return curves(smoke(norm__name="none"))


def test_initial_without_aux_losses_is_the_none_job(
    none_curves: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    none = smoke(norm__name="none")
    assert (
        smoke(norm__name="initial") == none
        and smoke(norm__name="init_norm").config_hash() == none.config_hash()
    )
    asked = replace(none, norm=replace(none.norm, name="initial"))  # what the arm asked for, as is
    # as asked, its calibration batch (320 rows, nothing to calibrate) shifts every later draw
    assert curves(asked) != none_curves
    # and that draw is the only difference: without it the curves are the none job's, bit for bit
    monkeypatch.setattr(InitialNorm, "needs_calibration", False)
    assert curves(asked) == none_curves


def test_continuous_on_aux_terms_only_without_aux_losses_is_the_none_job(none_curves: str) -> None:
    none = smoke(norm__name="none")
    raw_main = smoke(norm__name="continuous", norm__main_losses=False)
    assert raw_main == none  # main_losses back to its default, which none never reads
    asked = replace(none, norm=replace(none.norm, name="continuous", main_losses=False))
    assert curves(asked) == none_curves


def test_normalisers_that_act_are_kept() -> None:
    assert smoke(norm__name="clip").norm.name == "clip"  # clips the actor and critic gradients
    assert smoke().norm.name == "continuous"  # normalises the actor and critic losses
    for name in ("initial", "continuous"):
        cfg = smoke(norm__name=name, norm__main_losses=False, aux__losses=["caus"])
        assert (cfg.norm.name, cfg.norm.main_losses) == (name, False)  # aux terms to act on
    kept = smoke(norm__name="none", norm__main_losses=False)
    assert kept.norm.main_losses is False  # a none config as written keeps its hash
    code = make_config(profile="code", overrides={"norm.name": "initial", "aux.losses": []})
    assert code == make_config(profile="code", overrides={"norm.name": "none", "aux.losses": []})
    assert code.fidelity.legacy_initial_norm_shared and code.norm.eps == 1e-9  # the profile's own
