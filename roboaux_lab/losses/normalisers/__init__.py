"""Registered loss normalisers; importing this package registers every one of them."""

from roboaux_lab.losses.normalisers import clip, continuous, initial, none
from roboaux_lab.losses.normalisers.base import NORMALISERS, Normaliser

__all__ = ["NORMALISERS", "Normaliser", "clip", "continuous", "initial", "none"]
