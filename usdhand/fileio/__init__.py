"""Files written whole or not at all: output checks, atomic writes, signals (no pxr)."""
