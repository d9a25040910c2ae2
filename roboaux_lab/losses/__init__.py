"""Auxiliary losses and normalisers; importing this package registers all of them."""

from roboaux_lab.losses import (
    causality,
    normalisers,
    predict,
    proportionality,
    repeatability,
    temporal_coherence,
)
from roboaux_lab.losses.base import AUX_LOSSES, AuxBatch, AuxLoss, HeadShape
from roboaux_lab.losses.normalisers import NORMALISERS, Normaliser

__all__ = [
    "AUX_LOSSES",
    "NORMALISERS",
    "AuxBatch",
    "AuxLoss",
    "HeadShape",
    "Normaliser",
    "causality",
    "normalisers",
    "predict",
    "proportionality",
    "repeatability",
    "temporal_coherence",
]
