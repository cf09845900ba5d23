"""The decorator of twinrotor's leaf kernels: compiled, cached, no reference counting.

A numba function that takes an array increfs it on entry and decrefs it on every exit
(an atomic add each, ~20 cycles); numba's pruning pass removes such pairs only in simple
control flow, and the model's branches (direction-dependent coefficients, Coulomb sgn,
the stops) defeat it. With ``_nrt=False`` no pair is emitted at all. That is safe for a
kernel that allocates nothing and returns no array: it only borrows the arrays of its
caller, which keeps them alive. Every kernel decorated with ``leaf_kernel`` must be
such a leaf (numba refuses to compile an allocation in it).

The closed-loop period (``simulation.step``, ``control.dispatch.controller_step``, the
estimators, ``online_metrics.accumulate``, the gym's ``env_step``) is made of such leaves
too. A callee without an explicit ``_nrt`` is compiled with its caller's setting, so a
controller law that allocates (PID, LQR, cascade-plus, cascade-robust) says
``_nrt=True`` in its own decorator; the run loops that allocate the record and the
scratch (``simulation.kernel``) keep reference counting.

Measured: one RK4 step of the plant 245 -> 171 ns (CPU time, loaded 2-core machine),
bit for bit the same result.
"""

from __future__ import annotations

from numba import njit

leaf_kernel = njit(cache=True, error_model="numpy", _nrt=False)

inline_kernel = njit(cache=True, error_model="numpy", _nrt=False, inline="always")
"""A leaf kernel that numba also inlines (at its IR, before typing) into every compiled
caller: for the small kernels of the closed-loop period that take tuples of arrays or
that the RK4 step calls four times. numba passes an array as its 7-9 fields, so a call
taking the scratch tuple pushes ~60 values; LLVM does not inline such callees itself.
Bit for bit the same results (the gain: docs/performance.md). Inlined into a caller
*with* reference counting, the arrays taken out of tuples would be increfed there (2x
slower), so the callers in the run loop are leaves too (``simulation.kernel.span_loop``,
the rig's kernels)."""
