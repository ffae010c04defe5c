"""Compiled numeric kernels: numba's ``njit`` with the settings every kernel here uses.

A kernel is a plain Python function over floats and numpy arrays, compiled to machine code
by numba. Three settings hold for all of them:

- **compiled at import**: ``kernel`` requires the signature, so numba compiles when the
  module is imported (or loads the compiled code from its cache), never on a first call.
  A first call inside the setpoint stream's tick or a request must not wait for a compiler.
- **cached on disk** (``cache=True``): the machine code is kept next to the source in
  ``__pycache__`` (or, where that is not writable, in numba's user cache directory;
  ``NUMBA_CACHE_DIR`` chooses another place), so only the first import after an install or
  an edit of the source pays the compilation (about 0.2-1 s a kernel).
- **the GIL released** (``nogil=True``): a kernel planning a motion does not hold the
  interpreter lock, so the server's stream and executor threads run while it computes.

A step several kernels share can be a :func:`helper`: compiled into each kernel that calls
it (when that kernel compiles at import, or loads from the cache with the helper's code in
it), with no signature and no cache entry of its own, since loading each entry costs tens of
milliseconds at every import. A helper is never called from Python.

Floating-point semantics stay IEEE (no ``fastmath``): a kernel gives the values the same
operations give in Python, up to the last bit of the math library's functions.
"""

import numba

__all__ = ['helper', 'kernel']


def kernel(signature, **options):
    """Decorate a function as a compiled kernel of ``signature``.

    :param signature: numba signature string or list of them (e.g.
        ``'float64(float64[:], float64)'``); required, so the kernel compiles at import.
    :param options: further ``numba.njit`` options (e.g. ``error_model='numpy'`` where a
        division by zero must give ``inf`` as numpy does rather than raise).
    :returns: the decorator.
    :raises TypeError: without a signature.
    """
    if not signature:
        raise TypeError('kernel() needs the signature, e.g. kernel("float64(float64)"): '
                        'without it numba would compile at the first call')
    settings = {'cache': True, 'nogil': True}
    settings.update(options)
    return numba.njit(signature, **settings)


def helper(function):
    """Decorate a function as a helper of kernels: compiled into the kernels that call it.

    :param function: the Python function (floats and numpy arrays, as a kernel's body).
    :returns: its numba dispatcher, GIL released like the kernels; call it only from
        kernels (from Python it would compile at the first call).
    """
    return numba.njit(nogil=True)(function)
