"""Which body of the kernels runs: the numpy one always can, the numba one when installed and
asked for; and the lazy compilation of the numba bodies.

numba is an optional extra (``pip install 'usdhand[fast]'``). Importing it and loading the
cached kernels costs a fresh process more than a short bake saves (the figures are in
docs/performance.md), so ``USDHAND_NUMBA=1`` turns the compiled bodies on, ``USDHAND_NUMBA=0``
off, and without the variable they run only inside :func:`preferred` (a bake of
:data:`AUTO_WORK` vertex-frames or more). :func:`backend` says which one runs. A numba body is
written as a plain function under :func:`jit`: numba is imported, and the body compiled (or
loaded from numba's on-disk cache), on its first call, so ``import usdhand`` and a numpy run
never import numba. The numba bodies run without the GIL (``nogil``), so the deformer's
threads overlap in them too (the numpy bodies are many small array operations that hold it).
"""
from __future__ import annotations

import contextlib
import functools
import importlib.util
import os
from collections.abc import Callable, Iterator
from typing import Any

AUTO_WORK = 4_000_000
"""Vertex-frames from which a bake uses the installed kernels without being asked (e.g. 533
frames of 7,500 vertices, 133 of 30,000)."""
_preferred = False


@functools.cache
def installed() -> bool:
    """Whether numba can be imported."""
    return importlib.util.find_spec("numba") is not None


def available() -> bool:
    """Whether the numba bodies run: installed, and ``USDHAND_NUMBA=1`` (or the variable
    unset inside :func:`preferred`)."""
    asked = os.environ.get("USDHAND_NUMBA", "")
    wanted = _preferred if asked == "" else asked != "0"
    return wanted and installed()


@contextlib.contextmanager
def preferred(yes: bool = True) -> Iterator[None]:
    """Within the block, run the numba bodies when installed unless ``USDHAND_NUMBA`` says
    otherwise (a forked child started inside inherits it)."""
    global _preferred
    before, _preferred = _preferred, bool(yes)
    try:
        yield
    finally:
        _preferred = before


def backend() -> str:
    """``"numba"`` when the compiled bodies run, else ``"numpy"``."""
    return "numba" if available() else "numpy"


def preload() -> None:
    """Import numba now when the compiled bodies run (a bake calls this before it forks its
    deforming children, which then share the import instead of each paying it); nothing
    otherwise."""
    if available():
        import numba  # noqa: F401  # lazy: start-up time (numba is optional)


class Compiled:
    """A numba body: ``numba.njit(**options)`` of ``body``, applied on the first call.

    Another numba body may call it like any compiled function: numba types a global it does
    not know by its ``_numba_type_``, here the type of the dispatcher it stands for.
    """

    def __init__(self, body: Callable[..., Any], options: dict[str, Any]) -> None:
        self.body, self.options = body, options
        self.__doc__, self.__name__ = body.__doc__, body.__name__

    @functools.cached_property
    def dispatcher(self) -> Any:
        """The numba dispatcher (imports numba)."""
        from numba import njit  # lazy: start-up time (numba is optional)

        return njit(**self.options)(self.body)

    def __call__(self, *args: Any) -> Any:
        return self.dispatcher(*args)

    @property
    def _numba_type_(self) -> Any:
        from numba.core import types  # lazy: start-up time (numba is optional)

        return types.Dispatcher(self.dispatcher)


def jit(**options: Any) -> Callable[[Callable[..., Any]], Compiled]:
    """Decorate a numba body: ``@jit(cache=True, nogil=True)`` (numba's ``njit`` options),
    compiled on its first call (:class:`Compiled`)."""
    return lambda body: Compiled(body, options)
