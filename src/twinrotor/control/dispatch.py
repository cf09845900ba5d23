"""The compiled entry points of the built-in controllers: ``law_step`` and ``controller_step``.

The simulator, the batch runner and the gym environment call a law at each sampling
instant. A controller kind is an integer; each kind reads its gains vector, its nominal
parameter vector and its own slice of internal state ``cstate`` (which it may update:
integrators, filters, memories). See ``twinrotor.control.base`` for the recipe to add one.

The closed loop (``simulation.step``) receives the kind as a :class:`Law` and calls
``law_step(law, ...)``: a Law's numba type is :class:`LawType` (``Law(0)``, ...), so a
kernel taking one is compiled for that kind only, with only that kind's law in it (a
first ``simulate`` with the cascade compiles neither PID, LQR, cascade-plus nor
cascade-robust), and the compiled kernel is found in numba's on-disk cache by the next
process (the type pickles as its kind). A numba dispatcher passed as an argument would
also specialize, but its type is keyed by the object's identity, so a new process never
finds it in the cache and compiles again. ``controller_step(kind, ...)`` takes the
integer kind and branches over every law: for calls from Python
(``SampledController``) and the continuous accuracy reference.
"""

from __future__ import annotations

from numba import types
from numba.extending import (
    NativeValue,
    models,
    overload,
    register_model,
    typeof_impl,
    unbox,
)

from twinrotor.control.cascade import cascade_law, cascade_law_sharing
from twinrotor.control.cascade_plus import cascade_plus_law
from twinrotor.control.cascade_robust import STATE_SLOTS, cascade_robust_law
from twinrotor.control.lqr import lqr_law
from twinrotor.control.pid import pid_law
from twinrotor.control.program import program_law
from twinrotor.model.jit import inline_kernel, leaf_kernel

CASCADE = 0
PID = 1
LQR = 2
CASCADE_PLUS = 3
CASCADE_ROBUST = 4
PROGRAM = 5
STATUS_UNKNOWN_KIND = 99
STATE_SIZE = max(8, STATE_SLOTS)  # length of cstate every kind receives (cascade-robust's)
DIAG_SIZE = 4  # [omega_m*, omega_t*, gamma_psi, gamma_phi]; NaN where a kind has none


@inline_kernel
def _cascade(t, x, ref, gains, p, cstate, dt, diag):
    return cascade_law(x, ref, gains, p, diag)


@inline_kernel
def _pid(t, x, ref, gains, p, cstate, dt, diag):
    return pid_law(x, ref, gains, p, cstate, dt, diag)


@inline_kernel
def _lqr(t, x, ref, gains, p, cstate, dt, diag):
    return lqr_law(x, ref, gains, p, cstate, dt, diag)


@inline_kernel
def _cascade_plus(t, x, ref, gains, p, cstate, dt, diag):
    return cascade_plus_law(x, ref, gains, p, cstate, dt, diag)


@inline_kernel
def _cascade_robust(t, x, ref, gains, p, cstate, dt, diag):
    return cascade_robust_law(t, x, ref, gains, p, cstate, dt, diag)


@inline_kernel
def _program(t, x, ref, gains, p, cstate, dt, diag):
    return program_law(t, gains, dt, diag)


# every law behind the one signature of ``controller_step``, by kind
LAWS = {CASCADE: _cascade, PID: _pid, LQR: _lqr, CASCADE_PLUS: _cascade_plus,
        CASCADE_ROBUST: _cascade_robust, PROGRAM: _program}

# The batch's SIMD lanes (``simulation.lanes``) need the law inlined into their loop over
# the runs: a call in a loop stops LLVM's vectorizer. ``cascade_law`` itself stays a
# separately compiled kernel for the scalar loop (the compile helper caches it,
# ``simulation.precompile``); its twin below is the same source, inlined (its callees
# are inline kernels). The other laws call helpers of their own, so their lanes' loop
# stays scalar (still bit for bit the scalar loop's runs).
_cascade_law_inlined = inline_kernel(cascade_law.py_func)


@inline_kernel
def _cascade_in_lanes(t, x, ref, gains, p, cstate, dt, diag):
    return _cascade_law_inlined(x, ref, gains, p, diag)


LANE_LAWS = {**LAWS, CASCADE: _cascade_in_lanes}


@leaf_kernel
def controller_step(kind: int, t: float, x, ref, gains, p, cstate, dt: float, diag):
    """Voltages (u_m, u_t, status) for measured state x and reference sample ref at time t.

    ``ref`` = [psi*, phi*, dpsi*, dphi*, ddpsi*, ddphi*]; ``dt`` is the sampling period.
    """
    if kind == CASCADE:
        return _cascade(t, x, ref, gains, p, cstate, dt, diag)
    if kind == PID:
        return _pid(t, x, ref, gains, p, cstate, dt, diag)
    if kind == LQR:
        return _lqr(t, x, ref, gains, p, cstate, dt, diag)
    if kind == CASCADE_PLUS:
        return _cascade_plus(t, x, ref, gains, p, cstate, dt, diag)
    if kind == CASCADE_ROBUST:
        return _cascade_robust(t, x, ref, gains, p, cstate, dt, diag)
    if kind == PROGRAM:
        return _program(t, x, ref, gains, p, cstate, dt, diag)
    return 0.0, 0.0, STATUS_UNKNOWN_KIND


class Law:
    """A controller kind as a kernel argument whose numba type is the kind itself."""

    __slots__ = ("kind",)

    def __init__(self, kind: int) -> None:
        if kind not in LAWS:
            raise ValueError(f"unknown controller kind {kind!r} (known: {tuple(LAWS)})")
        self.kind = int(kind)

    def __repr__(self) -> str:
        return f"Law({self.kind})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Law) and other.kind == self.kind

    def __hash__(self) -> int:
        return hash(("Law", self.kind))


class LawType(types.Type):
    """numba type of a :class:`Law`: one type per kind, equal (and pickled) by its kind."""

    def __init__(self, kind: int) -> None:
        self.kind = kind
        super().__init__(name=f"Law({kind})")


@typeof_impl.register(Law)
def _typeof_law(value: Law, context) -> LawType:
    return LawType(value.kind)


register_model(LawType)(models.OpaqueModel)  # no data: everything is in the type


@unbox(LawType)
def _unbox_law(typ, obj, c):
    return NativeValue(c.context.get_constant_null(typ))


def law_step(law: Law, t: float, x, ref, gains, p, cstate, dt: float, diag):
    """``controller_step`` for ``law``'s kind; compiled, it holds only that kind's law
    (an integer kind is accepted too: then it is ``controller_step``)."""
    return controller_step(law.kind, t, x, ref, gains, p, cstate, dt, diag)


@overload(law_step, inline="always")
def _law_step(law, t, x, ref, gains, p, cstate, dt, diag):
    if isinstance(law, types.Integer):  # an integer kind: every law, chosen at run time
        def impl(law, t, x, ref, gains, p, cstate, dt, diag):
            return controller_step(law, t, x, ref, gains, p, cstate, dt, diag)
        return impl
    return _law_of_kind(law, LAWS)


def law_step_sharing(law: Law, t: float, x, ref, gains, p, cstate, dt: float, diag, terms,
                     shared: bool):
    """``law_step``, handing the law the model terms at x (``model.plant.state_terms``)
    that the closed loop computed for the plant: ``shared`` says that x and p are the
    plant's state and parameters bit for bit. The cascade then reads its M, C, G, F, the
    cable and Gamma from ``terms`` (``cascade.cascade_law_sharing``, the same result);
    the other laws compute their own."""
    return controller_step(law.kind, t, x, ref, gains, p, cstate, dt, diag)


@overload(law_step_sharing, inline="always")
def _law_step_sharing(law, t, x, ref, gains, p, cstate, dt, diag, terms, shared):
    if isinstance(law, LawType) and law.kind == CASCADE:
        def impl(law, t, x, ref, gains, p, cstate, dt, diag, terms, shared):
            return cascade_law_sharing(x, ref, gains, p, diag, terms, shared)
        return impl
    if not isinstance(law, (types.Integer, LawType)):
        return None  # as law_step: numba reports no matching signature

    def impl_ignoring_terms(law, t, x, ref, gains, p, cstate, dt, diag, terms, shared):
        return law_step(law, t, x, ref, gains, p, cstate, dt, diag)
    return impl_ignoring_terms


def lane_law_step(law: Law, t: float, x, ref, gains, p, cstate, dt: float, diag):
    """``law_step`` as the batch's lanes call it: the law inlined where it can be
    (``LANE_LAWS``), the same results."""
    return controller_step(law.kind, t, x, ref, gains, p, cstate, dt, diag)


@overload(lane_law_step, inline="always")
def _lane_law_step(law, t, x, ref, gains, p, cstate, dt, diag):
    return _law_of_kind(law, LANE_LAWS)


def _law_of_kind(law, table):
    """The implementation of an overload above for a ``Law``: ``table``'s law of its kind
    (None for another type: numba then reports no matching signature)."""
    if not isinstance(law, LawType):
        return None
    law_of_kind = table[law.kind]

    def impl(law, t, x, ref, gains, p, cstate, dt, diag):
        return law_of_kind(t, x, ref, gains, p, cstate, dt, diag)
    return impl
