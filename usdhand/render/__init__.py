"""Seeing the rig: headless pyrender images of posed or baked hands, and their comparison.

``gl`` imports pyrender (EGL, numpy-2 shim); ``scene`` the camera, lights, material and the
renderer; ``colors`` the ``--color`` modes; ``source`` what a stage holds to draw; ``images``
OpenImageIO writing and contact sheets; ``compare`` the idiff-like comparison; ``job`` the
``usdhand render`` verb. Nothing here is imported by ``import usdhand``: pyrender and a GL
context are only loaded when something is rendered.
"""
