"""Private compiled kernels (Numba, ``cache=True``): no argument checks, no I/O.

Each kernel sits behind a checked public wrapper and has a slow reference twin in ``tests/``.
"""
