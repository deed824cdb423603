"""Deformer stages and their registry (entry-point group ``usdhand.deformers``)."""
from usdhand.deformers.base import Deformer, FrameBatch
from usdhand.deformers.registry import available, get, register

__all__ = ["Deformer", "FrameBatch", "available", "get", "register"]
