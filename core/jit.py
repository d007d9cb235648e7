"""How the planner's compiled functions are compiled: numba's options, in one place.

Every compiled function is cached beside its source (``cache=True``): an install compiles it once
and later processes load it.  None is given a C callback wrapper
(``no_cfunc_wrapper``): nothing takes a compiled function's address, and numba builds and optimises
that wrapper for every function it compiles, a twentieth of a first compile.

Small functions of the search's loop are inlined into their callers, in one of two ways:

- :data:`jit_inline` marks the function ``alwaysinline`` for LLVM: numba compiles it once, and LLVM
  copies its machine-level code into each caller.  The cost-to-go is one (the heuristics under it
  are compiled once for the search's hot call site and its cold ones, not once a site).
- :data:`jit_ir_inline` makes numba splice the function's IR into each caller before typing it
  (numba's ``inline="always"``), which a first compile pays at every call site.  The heap's helpers
  are such: a helper that takes the open list as an argument updates its reference count at every
  call unless numba sees through it, and LLVM-inlined they made every search 5-20 % slower
  (``benchmarks/kernel_ab.py``).  So are the bounds under the cost-to-go, inlined into it.
"""

from __future__ import annotations

from typing import Any

from numba import njit

#: numba's options for every compiled function (``no_cfunc_wrapper`` is missing from numba's stubs).
_OPTIONS: dict[str, Any] = {"cache": True, "no_cfunc_wrapper": True}

#: A compiled function, cached: the default.
jit = njit(**_OPTIONS)
#: A compiled function that LLVM inlines at every call site (compiled once by numba).
jit_inline = njit(**_OPTIONS, forceinline=True)
#: A compiled function whose IR numba inlines, and types again, at every call site.
jit_ir_inline = njit(**_OPTIONS, inline="always")
