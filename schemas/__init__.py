"""Resource package ``usdhand.schemas``: the codeless HandRigAPI plugin (plugInfo.json,
generatedSchema.usda). It lives at the repository top level and ships inside the wheel."""
