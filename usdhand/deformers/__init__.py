"""The deformer stages (the interface and registry: :mod:`usdhand.stages`) and the stack."""
