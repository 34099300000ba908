"""
Argument types of the compiled (numba) kernels of the 1 kHz path, and their plain callees.

Read-only arrays of any layout: a caller's constant (``READY_POSE``), a strided view and a
fresh array are all accepted, and explicit signatures made of these types mean a call with
another type raises ``TypeError`` instead of compiling in the loop.

The scalar arithmetic of :mod:`dual_quaternion`, :mod:`screw_maps` and :mod:`segment` is
plain Python (those modules, and the tools that use them, do not load numba); importing this
module registers it with numba (``register_jitable``), so that the kernels call the same
functions, compiled where they call them.
"""
import numba
from numba.extending import register_jitable

from sclerp_mpc_ros.core import dual_quaternion, screw_maps, segment

FLOAT = numba.float64
VECTOR = numba.types.Array(FLOAT, 1, 'A', readonly=True)
MATRIX = numba.types.Array(FLOAT, 2, 'A', readonly=True)
TENSOR = numba.types.Array(FLOAT, 3, 'A', readonly=True)
FLAGS = numba.boolean[::1]
"""A fresh boolean vector (a kernel's per-joint flags)."""

for _function in (*dual_quaternion.SCALAR_FUNCTIONS, *screw_maps.SCALAR_FUNCTIONS,
                  segment.mean_twist):
    register_jitable(_function)
