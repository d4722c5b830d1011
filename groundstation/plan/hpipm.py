"""HPIPM's OCP-QP interior point, called directly in the library CasADi bundles.

Why not ``casadi.conic('hpipm')``: that interface builds HPIPM's dimensions, QP, solution
and workspace anew on every call, copies the QP out of CasADi's sparse matrices, and passes
no dual warm start. Measured on the planner's QPs (N = 330): about 10 ms of every call was
that set-up, on top of 2.3-3.5 ms per interior-point iteration; here the structures are
built once per shape, the stage matrices are written into numpy arrays that HPIPM reads in
place (``d_ocp_qp_set_all``), and a call costs about 1 ms besides the iterations.

The library is CasADi's own ``libhpipm.so`` (its headers ship beside it, in
``casadi/include``); every HPIPM structure is an opaque buffer of the size HPIPM reports,
so nothing here depends on their layout. The QP, in HPIPM's form, stage k = 0 … N:

    min  Σ ½ [u; x]ᵀ [[R, S], [Sᵀ, Q]] [u; x] + rᵀu + qᵀx
    s.t. x_{k+1} = A_k x_k + B_k u_k + b_k,
         lbx_k ≤ x_k ≤ ubx_k,  lbu_k ≤ u_k ≤ ubu_k,  lg_k ≤ C_k x_k + D_k u_k ≤ ug_k.

Every state and input is box-bounded. Matrices are column-major (Fortran) per stage: the
arrays below are (N + 1, columns, rows) in C order, so ``A[k]`` is A_k transposed as numpy
shows it. A stage with fewer rows or columns than the arrays' maximum uses the leading part
of its slice.
"""

import ctypes
import os
from ctypes import POINTER, byref, c_double, c_int, c_size_t, c_void_p

import casadi
import numpy as np

MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}
"""HPIPM's ``hpipm_mode``: its presets of the interior point's settings."""
STATUS = {0: "success", 1: "maximum iterations", 2: "minimum step length", 3: "NaN"}


def _load() -> ctypes.CDLL:
    """CasADi's ``libhpipm.so``. The calls below follow the HPIPM that CasADi 3.8 bundles
    (pyproject pins casadi below 3.9): ctypes cannot check a C signature, so another HPIPM
    would fail silently, not loudly."""
    path = os.path.join(os.path.dirname(casadi.__file__), "libhpipm.so")
    if casadi.__version__.split(".")[:2] != ["3", "8"] or not os.path.exists(path):
        raise ImportError(
            f"the planner calls the HPIPM bundled with CasADi 3.8 ({path}); found CasADi "
            f"{casadi.__version__}{'' if os.path.exists(path) else ' without it'}: install "
            "the project's pinned dependencies (pip install -e .)"
        )
    return ctypes.CDLL(path)


_lib = _load()
for _name in (
    "d_ocp_qp_dim_strsize",
    "d_ocp_qp_strsize",
    "d_ocp_qp_sol_strsize",
    "d_ocp_qp_ipm_arg_strsize",
    "d_ocp_qp_ipm_ws_strsize",
):
    getattr(_lib, _name).restype, getattr(_lib, _name).argtypes = c_size_t, []
_lib.d_ocp_qp_dim_memsize.restype, _lib.d_ocp_qp_dim_memsize.argtypes = c_size_t, [c_int]
for _name in ("d_ocp_qp_memsize", "d_ocp_qp_sol_memsize", "d_ocp_qp_ipm_arg_memsize"):
    getattr(_lib, _name).restype, getattr(_lib, _name).argtypes = c_size_t, [c_void_p]
_lib.d_ocp_qp_ipm_ws_memsize.restype = c_size_t
_lib.d_ocp_qp_ipm_ws_memsize.argtypes = [c_void_p, c_void_p]


def _buffer(size: int) -> ctypes.Array:
    return ctypes.create_string_buffer(int(size))


def _pointers(array: np.ndarray, ctype=c_double) -> ctypes.Array:
    """One pointer per leading index of a C-contiguous ``array`` (a C array of them)."""
    assert array.flags.c_contiguous
    addresses = array.ctypes.data + array.strides[0] * np.arange(len(array), dtype=np.uint64)
    return (POINTER(ctype) * len(array)).from_buffer_copy(addresses.astype(np.uint64).tobytes())


class OcpQp:
    """One QP shape: its data arrays, HPIPM's structures for it and its last solution.

    ``nx``, ``nu`` and ``ng`` have N + 1 entries (``nu[N]`` is 0). Every state and input
    is box-bounded, unless ``bounded`` is False (then none is).
    """

    def __init__(self, nx, nu, ng, bounded: bool = True) -> None:
        self.nx, self.nu, self.ng = (np.asarray(v, dtype=np.int32) for v in (nx, nu, ng))
        self.bounded = bounded
        n = len(self.nx) - 1
        self.horizon = n
        mx, mu, mg = int(self.nx.max()), max(int(self.nu.max()), 1), max(int(self.ng.max()), 1)

        def zeros(*shape):
            return np.zeros((n + 1, *shape))

        # data, column-major per stage (see the module's notes)
        self.A, self.B, self.b = zeros(mx, mx), zeros(mu, mx), zeros(mx)
        self.Q, self.S, self.R = zeros(mx, mx), zeros(mx, mu), zeros(mu, mu)
        self.q, self.r = zeros(mx), zeros(mu)
        self.lbx, self.ubx, self.lbu, self.ubu = zeros(mx), zeros(mx), zeros(mu), zeros(mu)
        self.C, self.D, self.lg, self.ug = zeros(mx, mg), zeros(mu, mg), zeros(mg), zeros(mg)
        # solution
        self.u, self.x, self.pi = zeros(mu), zeros(mx), zeros(mx)
        self.lam_lb, self.lam_ub = zeros(mx + mu + mg), zeros(mx + mu + mg)
        self.lam_lg, self.lam_ug = zeros(mg), zeros(mg)
        self._none = zeros(1)
        self._idxbx = np.tile(np.arange(mx, dtype=np.int32), (n + 1, 1))
        self._idxbu = np.tile(np.arange(mu, dtype=np.int32), (n + 1, 1))
        self._noidx = np.zeros((n + 1, 1), dtype=np.int32)

        p = _pointers
        none = p(self._none)
        self._data = (
            *(p(m) for m in (self.A, self.B, self.b, self.Q, self.S, self.R, self.q, self.r)),
            p(self._idxbx, c_int),
            p(self.lbx),
            p(self.ubx),
            p(self._idxbu, c_int),
            p(self.lbu),
            p(self.ubu),
            *(p(m) for m in (self.C, self.D, self.lg, self.ug)),
            none,
            none,
            none,
            none,
            p(self._noidx, c_int),
            p(self._noidx, c_int),
            none,
            none,
        )
        self._solution = (
            p(self.u),
            p(self.x),
            none,
            none,
            p(self.pi),
            p(self.lam_lb),
            p(self.lam_ub),
            p(self.lam_lg),
            p(self.lam_ug),
            none,
            none,
        )

        lib = _lib
        boxes = (self.nx, self.nu) if bounded else (0 * self.nx, 0 * self.nu)
        counts = [np.ascontiguousarray(v) for v in (self.nx, self.nu, *boxes, self.ng)]
        counts.append(np.zeros(n + 1, dtype=np.int32))  # no soft constraints
        self._counts = counts
        self._dim = _buffer(lib.d_ocp_qp_dim_strsize())
        self._dim_memory = _buffer(lib.d_ocp_qp_dim_memsize(n))
        lib.d_ocp_qp_dim_create(c_int(n), self._dim, self._dim_memory)
        lib.d_ocp_qp_dim_set_all(*(c.ctypes.data_as(POINTER(c_int)) for c in counts), self._dim)
        self._qp = _buffer(lib.d_ocp_qp_strsize())
        self._qp_memory = _buffer(lib.d_ocp_qp_memsize(self._dim))
        lib.d_ocp_qp_create(self._dim, self._qp, self._qp_memory)
        self._sol = _buffer(lib.d_ocp_qp_sol_strsize())
        self._sol_memory = _buffer(lib.d_ocp_qp_sol_memsize(self._dim))
        lib.d_ocp_qp_sol_create(self._dim, self._sol, self._sol_memory)
        self._solvers: dict = {}
        self.iterations = 0
        self.status = -1

    def _solver(self, mode: str, settings: dict):
        """HPIPM's settings and workspace for ``mode`` and ``settings``, built once."""
        key = (mode, *sorted(settings.items()))
        if key not in self._solvers:
            lib = _lib
            arg = _buffer(lib.d_ocp_qp_ipm_arg_strsize())
            arg_memory = _buffer(lib.d_ocp_qp_ipm_arg_memsize(self._dim))
            lib.d_ocp_qp_ipm_arg_create(self._dim, arg, arg_memory)
            lib.d_ocp_qp_ipm_arg_set_default(c_int(MODES[mode]), arg)
            for name, value in settings.items():
                ctype = c_double if isinstance(value, float) else c_int
                getattr(lib, f"d_ocp_qp_ipm_arg_set_{name}")(byref(ctype(value)), arg)
            ws = _buffer(lib.d_ocp_qp_ipm_ws_strsize())
            ws_memory = _buffer(lib.d_ocp_qp_ipm_ws_memsize(self._dim, arg))
            lib.d_ocp_qp_ipm_ws_create(self._dim, arg, ws, ws_memory)
            self._solvers[key] = (arg, ws, arg_memory, ws_memory)
        return self._solvers[key][:2]

    def keep_duals(self) -> None:
        """Make the last solution, with a zero primal step, the next solve's start: its
        multipliers and (inside HPIPM) its slacks stay; use with ``warm_start=2``."""
        self.u[:] = 0.0
        self.x[:] = 0.0
        _lib.d_ocp_qp_sol_set_all(*self._solution, self._sol)

    def solve(self, mode: str = "speed", **settings) -> bool:
        """Solve with the data arrays as they are; the solution lands in ``u``, ``x``,
        ``pi`` and ``lam_*``. True if HPIPM reports success.

        ``mode`` is HPIPM's preset; ``settings`` are fields of its ``d_ocp_qp_ipm_arg``
        set after it (``iter_max``, ``mu0``, ``tol_stat``, ``warm_start``, ``ric_alg``,
        ``update_fact_exit``, …; an int or a float, as HPIPM declares the field).
        """
        arg, ws = self._solver(mode, settings)
        _lib.d_ocp_qp_set_all(*self._data, self._qp)
        _lib.d_ocp_qp_ipm_solve(self._qp, self._sol, arg, ws)
        status, iterations = c_int(), c_int()
        _lib.d_ocp_qp_ipm_get_status(ws, byref(status))
        _lib.d_ocp_qp_ipm_get_iter(ws, byref(iterations))
        self.status, self.iterations = status.value, iterations.value
        _lib.d_ocp_qp_sol_get_all(self._sol, *self._solution)
        return self.status == 0

    @property
    def message(self) -> str:
        return STATUS.get(self.status, f"status {self.status}")
