"""The deformer-stage interface and the stage registry (entry-point group ``usdhand.deformers``).

Below the rig (no rig import): the rig's validation checks a stack's names against the
registry; the stages themselves live in :mod:`usdhand.deformers`.
"""
from usdhand.stages.base import Deformer, FrameBatch
from usdhand.stages.registry import available, get, register

__all__ = ["Deformer", "FrameBatch", "available", "get", "register"]
