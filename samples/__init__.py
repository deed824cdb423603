"""Resource package ``usdhand.samples``: the embedded sample data (e.g. creases.json).
It lives at the repository top level and ships inside the wheel."""
