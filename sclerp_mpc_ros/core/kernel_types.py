"""
Argument types of the compiled (numba) kernels of the 1 kHz path.

Read-only arrays of any layout: a caller's constant (``READY_POSE``), a strided view and a
fresh array are all accepted, and explicit signatures made of these types mean a call with
another type raises ``TypeError`` instead of compiling in the loop.
"""
import numba

FLOAT = numba.float64
VECTOR = numba.types.Array(FLOAT, 1, 'A', readonly=True)
MATRIX = numba.types.Array(FLOAT, 2, 'A', readonly=True)
