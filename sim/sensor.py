"""Angle sensor k at θ_k reading the encoder ring: exact geometry, signature, interpolation
error, noise, and the exact times its quadrature output changes.

**Geometry (Eq. 10–11, exact).** The shaft centre is at (X, Y) in the sensors' frame; the ring's
magnetic centre adds the ring eccentricity, which turns with the shaft. With
``x̃ = X cos θ_k + Y sin θ_k`` and ``ỹ = Y cos θ_k − X sin θ_k`` the sensor sits at
``θ_k* = θ_k − atan2(ỹ, R − x̃)`` seen from the ring centre (Eq. 11, no small-angle step), and it
faces the ring's material angle ``α_k = θ0 + θ_k*`` — the sign convention of Eq. 14, which gives
``m_k − θ_k ≈ θ0 + (X sin θ_k − Y cos θ_k)/R`` (rows ``[1, sin θ_k, −cos θ_k]`` of P in Eq. 15).
With that convention a point fixed to the ring is at the frame angle ``α − θ0``: a once-per-
revolution feature at ring angle β (eccentricity, runout) points along ``β − θ0``.

**Reading.** ``m_k = α_k + S_k(α_k) + n_k(t)`` (rad), where ``S_k(α) = σ(α) + ε_k(α + σ(α))``
holds the ring's field-angle error σ (``orbitrig.sim.encoder``) and the sensor's own interpolation error
ε_k: the sensing element gives ``sin = (1+g)·sin(ψ+φ) + o_s`` and ``cos = cos ψ + o_c`` of the
electrical angle ``ψ = n_s·P·(α + σ)`` (``n_s`` sensing periods per pole pair, 2 for AMR), and
``ε = (atan2(sin, cos) − ψ)/(n_s·P)`` is periodic in the pole pitch. ``S_k`` is tabulated over
one revolution (512 nodes per pole, values and exact derivatives) and evaluated by cubic Hermite
interpolation (error < 1e-12 rad, checked by the tests). ``n_k`` is the reading noise: Gaussian
knots every ``1/(2·noise_bandwidth_hz)`` (at most), linear in between.

**Crossing times.** The motion is the cubic Hermite interpolant of its samples (θ0 with ω, X and
Y with their velocities), so the reading is a continuous function of time. The tracker walks a
time grid (the motion grid, subdivided when the speed or the noise bandwidth needs it), and for
every switching level of the interpolator (``orbitrig.sim.icmq_model``) between two grid points it finds
the crossing time by safeguarded Newton iterations on that continuous reading (start: the cubic
through the grid values and slopes; stop below 1e-12 s). The grid only brackets: crossings are
exact as long as the reading does not rise past a switching level *and* fall back past the
hysteresis level within one grid step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import llvmlite.ir as llvm_ir
import numba
import numpy as np
from numba.core import cgutils, types
from numba.extending import intrinsic

from orbitrig.sim.encoder import Ring
from orbitrig.sim.errors import ModelError
from orbitrig.sim.icmq_model import Interpolator

TABLE_NODES_PER_POLE = 512
_TOL_S = 1e-12              # crossing-time tolerance (s); 8e-5 ticks at 80 MHz
NOISE_TABLE_BITS = 16
_U1 = np.uint64(1)          # kernels index with unsigned integers: no negative-index wrap-around
_AHEAD = 24                 # grid nodes between a table prefetch and its use

# A fixed table of standard normal draws, indexed by a hash of (stream seed, sample index): noise
# that is the same whatever the chunking, and costs one lookup.
_NORMALS = np.random.default_rng(0x6F726269).standard_normal(1 << NOISE_TABLE_BITS)
_NORMALS = (_NORMALS - _NORMALS.mean()) / _NORMALS.std()


def normal_table() -> np.ndarray:
    """The shared table of standard normal values used by every hashed noise stream."""
    return _NORMALS


@dataclass(frozen=True)
class SensorErrors:
    """Imperfections of one sensor's sin/cos (fractions of the amplitude, degrees) and noise."""

    offset_sin: float = 0.0
    offset_cos: float = 0.0
    gain_mismatch: float = 0.0
    phase_mismatch_deg: float = 0.0
    noise_rad: float = 0.0                 # RMS of the reading noise (rad of shaft angle)
    noise_bandwidth_hz: float = 5000.0     # noise knots at least every 1/(2·bandwidth)

    def __post_init__(self) -> None:
        for name in ("offset_sin", "offset_cos", "gain_mismatch"):
            if abs(getattr(self, name)) >= 0.2:
                raise ModelError(f"sensor: |{name}| must be < 0.2 of the signal amplitude")
        if abs(self.phase_mismatch_deg) >= 10:
            raise ModelError("sensor: |phase_mismatch_deg| must be < 10")
        if self.noise_rad < 0 or not self.noise_bandwidth_hz > 0:
            raise ModelError("sensor: noise_rad >= 0 and noise_bandwidth_hz > 0 required")


@dataclass
class AngleSensor:
    """One angle sensor (AMR + iC-MQ) at ``angle_rad`` around the ring.

    ``channel``/``b_channel``/``z_channel``: FPGA inputs wired to A, B and the index (−1: not
    wired). ``noise_seed`` seeds the reading noise (and the sampling phase)."""

    name: str
    angle_rad: float
    ring: Ring
    interpolator: Interpolator
    errors: SensorErrors = field(default_factory=SensorErrors)
    channel: int = 0
    b_channel: int = -1
    z_channel: int = -1
    noise_seed: int = 0

    def __post_init__(self) -> None:
        p = self.ring.pole_pairs
        self.K = self.interpolator.counts_per_rad(p)
        self.states_per_rev = self.interpolator.states_per_rev(p)
        self.h = self.interpolator.hysteresis_states
        self._build_table()
        rng = np.random.default_rng([self.noise_seed & 0xFFFFFFFF, 0x53414D50])   # "SAMP"
        self.sample_phase_s = float(rng.uniform(0, 1.0 / self.interpolator.sample_rate_hz))

    # -- the static reading ------------------------------------------------------------------
    def interpolation_error(self, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ε_k and dε_k/dβ at field angles β (rad of shaft): the sin/cos imperfections."""
        e = self.errors
        k = self.interpolator.sensing_periods * self.ring.pole_pairs
        psi = k * np.asarray(beta, dtype=np.float64)
        ph = math.radians(e.phase_mismatch_deg)
        s = (1 + e.gain_mismatch) * np.sin(psi + ph) + e.offset_sin
        c = np.cos(psi) + e.offset_cos
        ds = (1 + e.gain_mismatch) * np.cos(psi + ph)
        dc = -np.sin(psi)
        err = np.angle(np.exp(1j * (np.arctan2(s, c) - psi)))   # wrapped to (−π, π]
        dpsi_m = (c * ds - s * dc) / (s * s + c * c)
        return err / k, dpsi_m - 1.0

    def static_error(self, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """S_k(α) = σ(α) + ε_k(α + σ(α)) and its derivative, computed directly (no table)."""
        sig, dsig = self.ring.field_error(alpha)
        eps, deps = self.interpolation_error(np.asarray(alpha) + sig)
        return sig + eps, dsig + deps * (1 + dsig)

    def _build_table(self) -> None:
        n = TABLE_NODES_PER_POLE * self.ring.n_poles
        a = np.arange(n + 1) * (2 * np.pi / n)
        v, d = self.static_error(a)
        v[-1], d[-1] = v[0], d[0]
        if np.min(1 + d) < 0.2:
            raise ModelError(f"sensor '{self.name}': the ring signature and interpolation errors "
                             "are so large that the reading is not monotonic in the shaft angle; "
                             "reduce signature_rms_rad / distortion_rad / the sin-cos errors")
        self.table_v = np.ascontiguousarray(v)
        self.table_d = np.ascontiguousarray(d)
        self.table_inv_h = n / (2 * np.pi)
        # |S''| bound (with margin) for the tracker's Newton stopping rule
        self.s2max = 2.0 * float(np.max(np.abs(np.diff(d)))) * self.table_inv_h

    def table_error(self, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """S_k(α) and S_k'(α) as the tracker evaluates them (from the table)."""
        a = np.ascontiguousarray(np.asarray(alpha, dtype=np.float64).reshape(-1))
        v = np.empty_like(a)
        d = np.empty_like(a)
        _table_many(a, self.table_v, self.table_d, self.table_inv_h, v, d)
        return v, d

    def geometry(self) -> np.ndarray:
        """Constants of :func:`material_angles` for this sensor (float64[10]; all sensors on
        one ring share the eccentricity entries 4 and 5)."""
        r = self.ring
        return np.array([math.cos(self.angle_rad), math.sin(self.angle_rad), self.angle_rad,
                         r.radius_m, r.eccentricity_m, r.eccentricity_rad, self.K, 0.5 * self.h,
                         self.errors.noise_rad, 0.0], dtype=np.float64)

    def reading_static(self, theta0: np.ndarray, x: float = 0.0, y: float = 0.0
                       ) -> np.ndarray:
        """Noise-free reading m_k (rad) for shaft angles θ0 with the centre held at (x, y)."""
        th = np.asarray(theta0, dtype=np.float64)
        alpha = self.material_angle(th, x, y)
        return alpha + self.table_error(alpha)[0].reshape(alpha.shape)

    def material_angle(self, theta0: np.ndarray, x: np.ndarray | float, y: np.ndarray | float
                       ) -> np.ndarray:
        """α_k = θ0 + θ_k* (Eq. 11 exactly, ring eccentricity included) (rad)."""
        r = self.ring
        th = np.asarray(theta0, dtype=np.float64)
        X = x + r.eccentricity_m * np.cos(r.eccentricity_rad - th)
        Y = y + r.eccentricity_m * np.sin(r.eccentricity_rad - th)
        ck, sk = math.cos(self.angle_rad), math.sin(self.angle_rad)
        xt = X * ck + Y * sk
        yt = Y * ck - X * sk
        return th + self.angle_rad - np.arctan2(yt, r.radius_m - xt)

    # -- truth -------------------------------------------------------------------------------
    def first_state(self, c0: float) -> int:
        """Output state at arm for a count ``c0`` at t = 0."""
        return int(math.floor(c0))

    def signature(self, q0: int, edge_mode: str = "both") -> np.ndarray:
        """Truth signature of the captured channel A (rad per edge of one revolution).

        Entry i belongs to the recorded edges n ≡ i (mod edges per revolution), n = 0 being the
        first edge captured after arm (from state ``q0``): the true angle θ0 + θ_k at which that
        edge happens with the shaft centred and at rest, minus its nominal angle b/K (b: the
        interpolator boundary it crosses). Everything periodic is included: pitch errors,
        distortion, eccentricity, interpolation error and the constant hysteresis lag."""
        step = {"both": 2, "rising": 4, "falling": 4}[edge_mode]
        want = {"both": None, "rising": 0, "falling": 2}[edge_mode]
        b = q0 + 1
        while (b & 1) or (want is not None and (b & 3) != want):
            b += 1
        n_e = self.states_per_rev // step
        levels = b + step * np.arange(n_e, dtype=np.float64)
        target = levels + 0.5 * self.h
        return self._solve_signature(levels, target)

    def _solve_signature(self, levels: np.ndarray, target: np.ndarray) -> np.ndarray:
        # Newton on u = θ0 + θ_k for the centred shaft, from the nominal angle
        u = target / self.K
        r = self.ring
        ck, sk = math.cos(self.angle_rad), math.sin(self.angle_rad)
        for _ in range(60):
            th = u - self.angle_rad
            ang = r.eccentricity_rad - th
            X = r.eccentricity_m * np.cos(ang)
            Y = r.eccentricity_m * np.sin(ang)
            dX = r.eccentricity_m * np.sin(ang)          # d/dθ0
            dY = -r.eccentricity_m * np.cos(ang)
            xt, yt = X * ck + Y * sk, Y * ck - X * sk
            dxt, dyt = dX * ck + dY * sk, dY * ck - dX * sk
            den = r.radius_m - xt
            alpha = th + self.angle_rad - np.arctan2(yt, den)
            dalpha = 1.0 - (den * dyt + yt * dxt) / (den * den + yt * yt)
            s, ds = self.table_error(alpha)
            g = self.K * (alpha + s) - target
            step = g / (self.K * dalpha * (1 + ds))
            u = u - step
            if np.max(np.abs(step)) < 1e-15 * max(1.0, float(np.max(np.abs(u)))):
                break
        return u - levels / self.K


# --- compiled kernels ----------------------------------------------------------------------
@intrinsic
def _prefetch(typingctx, arr, idx):
    """Ask the CPU to bring ``arr[idx]`` into its caches (a hint: no effect on any value)."""
    sig = types.void(arr, idx)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1]], wraparound=False)
        i32 = llvm_ir.IntType(32)
        fnty = llvm_ir.FunctionType(llvm_ir.VoidType(), [cgutils.voidptr_t, i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")
        # read access, keep in all cache levels, data cache
        builder.call(fn, [builder.bitcast(ptr, cgutils.voidptr_t), llvm_ir.Constant(i32, 0),
                          llvm_ir.Constant(i32, 3), llvm_ir.Constant(i32, 1)])
        return context.get_dummy_value()
    return sig, codegen


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _hermite(p0, p1, m0, m1, f):
    """Cubic Hermite value and d/df on [0, 1] (m0, m1: end slopes per unit f)."""
    f2 = f * f
    f3 = f2 * f
    val = (2 * f3 - 3 * f2 + 1) * p0 + (f3 - 2 * f2 + f) * m0 + (-2 * f3 + 3 * f2) * p1 \
        + (f3 - f2) * m1
    der = (6 * f2 - 6 * f) * (p0 - p1) + (3 * f2 - 4 * f + 1) * m0 + (3 * f2 - 2 * f) * m1
    return val, der


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def hermite_value(p0, p1, m0, m1, f):
    """Cubic Hermite value on [0, 1] (m0, m1: end slopes per unit f)."""
    f2 = f * f
    f3 = f2 * f
    return (2 * f3 - 3 * f2 + 1) * p0 + (f3 - 2 * f2 + f) * m0 + (-2 * f3 + 3 * f2) * p1 \
        + (f3 - f2) * m1


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def motion_value(i, f, th, om, x, vx, y, vy, dt):
    """θ0, X, Y at fraction f of motion interval i (Hermite, values only)."""
    f2 = f * f
    f3 = f2 * f
    h00 = 2 * f3 - 3 * f2 + 1
    h10 = (f3 - 2 * f2 + f) * dt
    h01 = -2 * f3 + 3 * f2
    h11 = (f3 - f2) * dt
    a = np.uint64(i)              # an unsigned index needs no negative-index wrap-around
    b = a + _U1
    return (h00 * th[a] + h10 * om[a] + h01 * th[b] + h11 * om[b],
            h00 * x[a] + h10 * vx[a] + h01 * x[b] + h11 * vx[b],
            h00 * y[a] + h10 * vy[a] + h01 * y[b] + h11 * vy[b])


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _table(alpha, tv, td, inv_h):
    """S(α), S'(α) from the periodic table (nodes 0..N, node N = node 0)."""
    n = tv.size - 1
    u = alpha * inv_h
    u -= n * math.floor(u * (1.0 / n))
    i = int(u)                    # >= 0: u is reduced to [0, n] (up to rounding)
    if i >= n:
        i = n - 1
    f = u - i
    h = 1.0 / inv_h
    a = np.uint64(i)
    b = a + _U1
    v, d = _hermite(tv[a], tv[b], td[a] * h, td[b] * h, f)
    return v, d * inv_h


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _table_row(alpha, n, inv_h):
    """The table row of α (as :func:`_table` finds it)."""
    u = alpha * inv_h
    u -= n * math.floor(u * (1.0 / n))
    i = int(u)
    return n - 1 if i >= n else i


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _table_many(alpha, tv, td, inv_h, out_v, out_d):
    for k in range(alpha.size):
        v, d = _table(alpha[k], tv, td, inv_h)
        out_v[k] = v
        out_d[k] = d


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _mix(z):
    """splitmix64 finaliser (uint64 → uint64)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def hashed_normal(seed, index, normals):
    """A standard normal value for (seed, index): the same whatever the chunking."""
    z = _mix(np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(index))
    return normals[z & np.uint64(normals.size - 1)]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def hashed_normals(seed, first, count, normals):
    """``count`` hashed normals for indices first, first+1, … (float64 array)."""
    out = np.empty(count, np.float64)
    for k in range(count):
        out[k] = hashed_normal(seed, first + k, normals)
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def motion_at(i, f, th, om, x, vx, y, vy, dt):
    """θ0, X, Y and their d/df at fraction f of motion interval i (Hermite)."""
    a = np.uint64(i)
    b = a + _U1
    t0, d0 = _hermite(th[a], th[b], om[a] * dt, om[b] * dt, f)
    x0, dx = _hermite(x[a], x[b], vx[a] * dt, vx[b] * dt, f)
    y0, dy = _hermite(y[a], y[b], vy[a] * dt, vy[b] * dt, f)
    return t0, d0, x0, dx, y0, dy


@numba.njit(cache=True, nogil=True, error_model="numpy")
def material_angles(th, om, x, vx, y, vy, geo):
    """α_k = θ0 + θ_k* (Eq. 11 exactly, ring eccentricity included) and dα_k/dt at the motion
    samples, for each sensor (rows of ``geo``, see :meth:`AngleSensor.geometry`); (rad, rad/s)
    arrays of shape (sensors, samples)."""
    ns = geo.shape[0]
    n = th.size
    al = np.empty((ns, n))
    dal = np.empty((ns, n))
    e, eb = geo[0, 4], geo[0, 5]
    for k in range(n):
        X, Y, dX, dY = x[k], y[k], vx[k], vy[k]
        if e != 0.0:
            ang = eb - th[k]
            ca = math.cos(ang)
            sa = math.sin(ang)
            X += e * ca
            Y += e * sa
            dX += e * sa * om[k]
            dY -= e * ca * om[k]
        for r in range(ns):
            ck, sk, thk, R = geo[r, 0], geo[r, 1], geo[r, 2], geo[r, 3]
            xt = X * ck + Y * sk
            yt = Y * ck - X * sk
            dxt = dX * ck + dY * sk
            dyt = dY * ck - dX * sk
            den = R - xt
            z = yt / den
            if abs(z) < 1e-2:          # atan by its series: exact to rounding for |z| < 1e-2
                z2 = z * z
                phi = z * (1.0 - z2 * (1.0 / 3.0 - z2 * (0.2 - z2 * (1.0 / 7.0 - z2 / 9.0))))
            else:
                phi = math.atan2(yt, den)
            al[r, k] = th[k] + thk - phi
            dal[r, k] = om[k] - (den * dyt + yt * dxt) / (den * den + yt * yt)
    return al, dal


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _count(i, f, al, dal, dt, K, tv, td, inv_h):
    """Noise-free count c = K(α + S(α)) and dc/df at fraction f of interval i."""
    p = np.uint64(i)
    q = p + _U1
    a, da = _hermite(al[p], al[q], dal[p] * dt, dal[q] * dt, f)
    s, ds = _table(a, tv, td, inv_h)
    return K * (a + s), K * da * (1.0 + ds)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _eval(i, f, fa, fb, na, nb, al, dal, dt, K, tv, td, inv_h):
    c, dc = _count(i, f, al, dal, dt, K, tv, td, inv_h)
    w = (f - fa) / (fb - fa)
    return c + K * (na + (nb - na) * w), dc + K * (nb - na) / (fb - fa)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _grow(a, m):
    b = np.empty(2 * a.size + 16, a.dtype)
    b[:m] = a[:m]
    return b


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _at_node(k, al, dal, dt, K, tv, td, inv_h):
    """Noise-free count and dc/df at grid node k (the motion sample itself)."""
    u = np.uint64(k)
    s, ds = _table(al[u], tv, td, inv_h)
    return K * (al[u] + s), K * dal[u] * dt * (1.0 + ds)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _sub_point(i, j, n_sub, al, dal, dt, K, tv, td, inv_h):
    """Noise-free count and dc/df at sub-grid point j (0..n_sub) of interval i."""
    if j == 0:
        return _at_node(i, al, dal, dt, K, tv, td, inv_h)
    if j == n_sub:
        return _at_node(i + 1, al, dal, dt, K, tv, td, inv_h)
    return _count(i, j / n_sub, al, dal, dt, K, tv, td, inv_h)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def track(g0, n_int, n_sub, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz, exact, state):
    """Continuous-tracking transitions over the intervals [0, n_int) of this window.

    Sample k of ``al``/``dal`` (material angle and its rate) is grid point g0 + k, at time
    (g0 + k)·dt; ``nz`` holds the reading-noise knots (rad) at the n_int·n_sub + 1 sub-grid
    points; ``s2max`` bounds |S''| (rad⁻¹), for the Newton stopping rule. ``exact`` (bit 0: A
    boundaries, i.e. even states; bit 1: B boundaries) selects the transitions solved to 1e-12 s;
    the others are placed by one Newton step on the cubic through the grid values and slopes
    (error far below 1 µs; :func:`refine` solves them where that is not enough). ``state[0]`` is
    the output state q, updated. Returns (times s, states entered, solved flags)."""
    total = n_int * n_sub
    c0 = np.empty(total + 1)
    d0 = np.empty(total + 1)
    cap = 64 + 4 * n_int
    out_t = np.empty(cap, np.float64)
    out_q = np.empty(cap, np.int64)
    out_x = np.empty(cap, np.bool_)
    if n_sub == 1:                  # the common grid: constant sub-step, divisions by 1 folded
        _sub_points(n_int, 1, al, dal, dt, K, tv, td, inv_h, c0, d0)
    else:
        _sub_points(n_int, n_sub, al, dal, dt, K, tv, td, inv_h, c0, d0)
    m = 0
    G = 0
    while True:
        # the walker writes into fixed arrays and stops before a sub-interval that might not
        # fit; the arrays grow here, outside the hot loop
        if n_sub == 1:
            m, G = _walk_one(G, m, g0, n_int, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz,
                             exact, state, c0, d0, out_t, out_q, out_x)
        else:
            m, G = _walk_many(G, m, g0, n_int, n_sub, dt, al, dal, K, h2, tv, td, inv_h, s2max,
                              nz, exact, state, c0, d0, out_t, out_q, out_x)
        if G >= total:
            break
        out_t = _grow(out_t, m)
        out_q = _grow(out_q, m)
        out_x = _grow(out_x, m)
    return out_t[:m], out_q[:m], out_x[:m]


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _sub_points(n_int, n_sub, al, dal, dt, K, tv, td, inv_h, c0, d0):
    """Noise-free count and dc/df at the n_int·n_sub + 1 sub-grid points (one pass).

    The table rows of node i + _AHEAD are prefetched meanwhile: a step's window sweeps the
    whole table (several revolutions), which does not stay in the caches from one step to
    the next."""
    n = tv.size - 1
    G = 0
    for i in range(n_int):
        if i + _AHEAD <= n_int:
            r = np.uint64(_table_row(al[np.uint64(i + _AHEAD)], n, inv_h))
            _prefetch(tv, r)
            _prefetch(td, r)
        for j in range(n_sub):
            c0[G], d0[G] = _sub_point(i, j, n_sub, al, dal, dt, K, tv, td, inv_h)
            G += 1
    c0[G], d0[G] = _at_node(n_int, al, dal, dt, K, tv, td, inv_h)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _walk_one(G0, m, g0, n_int, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz, exact, state, c0,
              d0, out_t, out_q, out_x):
    return _walk(G0, m, g0, n_int, 1, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz, exact, state,
                 c0, d0, out_t, out_q, out_x)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _walk_many(G0, m, g0, n_int, n_sub, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz, exact,
               state, c0, d0, out_t, out_q, out_x):
    return _walk(G0, m, g0, n_int, n_sub, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz, exact,
                 state, c0, d0, out_t, out_q, out_x)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _walk(G0, m, g0, n_int, n_sub, dt, al, dal, K, h2, tv, td, inv_h, s2max, nz, exact, state,
          c0, d0, out_t, out_q, out_x):
    """The transitions of sub-intervals G0, G0+1, … (see :func:`track`), written from index m;
    stops before a sub-interval whose transitions might not fit. Returns (m, next G)."""
    q = state[0]
    cap = out_t.size
    tol_f = _TOL_S / dt
    w = 1.0 / n_sub
    i0 = G0 // n_sub
    G = G0
    na = nz[np.uint64(G)]
    c0a, d0a = c0[np.uint64(G)], d0[np.uint64(G)]
    c_a = c0a + K * na
    for i in range(i0, n_int):
        iu = np.uint64(i)
        for j in range(G - i * n_sub, n_sub):
            fa = j * w
            fb = 1.0 if j == n_sub - 1 else (j + 1) * w
            b = np.uint64(G + 1)
            nb = nz[b]
            c0b, d0b = c0[b], d0[b]
            c_b = c0b + K * nb
            # the state moves towards c_b in one direction: at most |c_b − q| + 1 transitions
            if m + abs(c_b - q) + 3.0 > cap:
                state[0] = q
                return m, G
            G += 1
            slope = K * (nb - na) / w
            dc_a = d0a + slope
            dc_b = d0b + slope
            flo = fa
            while True:
                up = q + 1 + h2
                dn = q - h2
                if c_b >= up:
                    L = up
                    d = 1
                    bnd = q + 1
                elif c_b < dn:
                    L = dn
                    d = -1
                    bnd = q
                else:
                    break
                want = (exact >> (bnd & 1)) & 1
                # first guess: one Newton step on the cubic through the end values and slopes
                s = (L - c_a) / (c_b - c_a) if c_b != c_a else 0.5
                pv, pd = _hermite(c_a, c_b, dc_a * w, dc_b * w, s)
                if pd * d > 0:
                    s2 = s - (pv - L) / pd
                    if 0.0 <= s2 <= 1.0:
                        s = s2
                f = fa + s * w
                lo = flo
                hi = fb
                if f <= lo or f >= hi:
                    f = 0.5 * (lo + hi)
                if want:
                    # a bound of |c''| on the interval: slope change plus the table's curvature
                    da = max(abs(dal[iu]), abs(dal[iu + _U1])) * dt
                    curv = abs(d0b - d0a) / w + K * s2max * da * da
                    for _ in range(80):
                        c, dc = _eval(i, f, fa, fb, na, nb, al, dal, dt, K, tv, td, inv_h)
                        g = c - L
                        if d * g < 0:
                            lo = f
                        else:
                            hi = f
                        if dc * d > 0:
                            step = g / dc
                            fn = f - step
                            if lo < fn < hi:
                                a = abs(step)
                                f = fn
                                if a < tol_f or curv * a * a < 2.0 * tol_f * abs(dc):
                                    break
                                continue
                        f = 0.5 * (lo + hi)
                        if hi - lo < tol_f:
                            break
                q += d
                out_t[m] = (g0 + i) * dt + f * dt
                out_q[m] = q
                out_x[m] = want != 0
                m += 1
                flo = f
            c0a, d0a, na, c_a = c0b, d0b, nb, c_b      # c_a of the next: this c_b, exactly
    state[0] = q
    return m, G


@numba.njit(cache=True, nogil=True, error_model="numpy")
def close_unsolved(times, solved, gap_s):
    """Indices (ascending) of the transitions not solved exactly (``solved`` False) that lie
    less than ``gap_s`` (s) from their predecessor or successor in ``times``: those whose
    placement the minimum transition distance could turn into a shifted edge."""
    n = times.size
    out = np.empty(n, np.int64)
    m = 0
    for k in range(n):
        if solved[k]:
            continue
        if (k > 0 and times[k] - times[k - 1] < gap_s) or \
                (k + 1 < n and times[k + 1] - times[k] < gap_s):
            out[m] = k
            m += 1
    return out[:m]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def refine(times, states, q_before, g0, n_int, n_sub, dt, al, dal, K, h2, tv, td, inv_h, nz,
           which):
    """Solve the transitions ``which`` (indices into this window's ``times``/``states``, the
    state before the first being ``q_before``) to 1e-12 s by bisection on the reading, inside
    the sub-interval the first placement found."""
    for r in range(which.size):
        k = which[r]
        q = states[k]
        prev = q_before if k == 0 else states[k - 1]
        up = q > prev
        L = q + h2 if up else q + 1 - h2
        u = times[k] / dt - g0
        i = min(max(int(math.floor(u)), 0), n_int - 1)
        j = min(max(int(math.floor((u - i) * n_sub)), 0), n_sub - 1)
        fa = j / n_sub
        fb = 1.0 if j == n_sub - 1 else (j + 1) / n_sub
        G = i * n_sub + j
        na, nb = nz[G], nz[G + 1]
        lo, hi = fa, fb
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            c, _ = _eval(i, mid, fa, fb, na, nb, al, dal, dt, K, tv, td, inv_h)
            if (c < L) == up:
                lo = mid
            else:
                hi = mid
            if (hi - lo) * dt < _TOL_S:
                break
        times[k] = (g0 + i) * dt + 0.5 * (lo + hi) * dt


@numba.njit(cache=True, nogil=True, error_model="numpy")
def track_sampled(g0, n_int, dt, al, dal, K, h2, tv, td, inv_h, noise_rad, seed, normals,
                  state, rate, phase, latency):
    """Sampling-mode transitions: the reading is sampled at n/rate + phase (s) for the samples
    inside this window's intervals (white noise per sample); the output moves at the sample
    instant + latency. ``state[0]`` = q, ``state[1]`` = the next sample's index (updated)."""
    q = state[0]
    n = state[1]
    t_end = (g0 + n_int) * dt
    cap = 64 + 4 * n_int
    out_t = np.empty(cap, np.float64)
    out_q = np.empty(cap, np.int64)
    m = 0
    while True:
        ts = n / rate + phase
        if ts >= t_end:
            break
        u = ts / dt - g0
        i = int(math.floor(u))
        if i < 0:
            i = 0
        f = u - i
        c, _ = _count(i, f, al, dal, dt, K, tv, td, inv_h)
        if noise_rad > 0:
            c += K * noise_rad * hashed_normal(seed, n, normals)
        while True:
            if c >= q + 1 + h2:
                q += 1
            elif c < q - h2:
                q -= 1
            else:
                break
            if m >= out_t.size:
                out_t = _grow(out_t, m)
                out_q = _grow(out_q, m)
            out_t[m] = ts + latency
            out_q[m] = q
            m += 1
        n += 1
    state[0] = q
    state[1] = n
    return out_t[:m], out_q[:m]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def count_at(i, f, al, dal, dt, K, tv, td, inv_h):
    """Noise-free count at fraction f of interval i of a window (e.g. the state at arm)."""
    c, _ = _count(i, f, al, dal, dt, K, tv, td, inv_h)
    return c
