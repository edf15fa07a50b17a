"""MURAL's device side: device types alpha* (13) and the time allocation tau* (P2', Theorem 2).

ROS-free and numpy only. Every function is batched over N environments x M devices; there is
no Python loop over devices or environments. One environment with a free tau takes
``_mural_single`` (``SINGLE_FAST_PATH``), which gives the batched code's answer bit for bit.
Specification: ``shared/docs/model.md`` sections 2, 3 and 6; the paper's Sec. IV-B and its
appendices B-D (``shared/paper/mural-excerpt.tex``).

The constraints (model.md section 6)
------------------------------------
Per device, with e = E / T (the residual battery spread over the slot, W), the draw while
offloading ``d_off = p_loc + P_m`` and the draw while harvesting ``d_hv = p_loc - eps hhat P0``
(p_loc = k f^3 when computing locally, else 0), the phase-1 draw is ``d1 = d_off`` for a type-1
device and ``d1 = d_hv`` for a type-2 device, the phase-2 draw ``d2`` the other one. Energy
causality at the end of phase 1 (17a) and of the slot (17b) read ``a tau <= b`` with

    phase 1:     a0 = d1,                 b0 = e        (17a; a type-2 device harvests here)
    whole slot:  a1 = d1 - d2 = +-(P_m + eps hhat P0),  b1 = e - d2        (17b)

which, times T, are model.md's ``(p_loc + tx) T tau <= E``, ``(tx + p_h) T tau <= E +
(p_h - p_loc) T`` (type-1) and ``(p_loc - p_h) T tau <= E``, ``-(tx + p_h) T tau <= E -
(p_loc + tx) T`` (type-2). They are kept per unit of slot time; shortfalls are reported in J.
The battery is linear within a phase, so these two instants suffice. ``a > 0`` gives an upper
bound b / a, ``a < 0`` a lower bound, ``a = 0`` holds iff ``b >= 0``. The paper's (B.3) divides
by (1 - 2 alpha) without flipping the inequality for alpha = 1; that error is not reproduced.

Every bound is relaxed by TAU_TOL = 1e-12 of the slot (``_bounds``), so that rounding cannot
cut off a device that sits exactly at its limit (E = Theta_s, say). All arithmetic is
elementwise or a per-row sum in a fixed order (no BLAS), so N environments in one call give bit
for bit what N single calls give.

Known simplifications, shared with model.md and the simulator: the battery capacity is not
part of the constraints (harvest that would overflow the battery still counts as available), and
a device harvests only outside its offloading phase even when it has no target UAV
(tx_power = 0).
"""
from __future__ import annotations

import numpy as np

from wpmec_sim.config import TAU_RULES
from wpmec_sim.physics import DeviceDecision, alpha_threshold

OBJECTIVES = ("efficiency", "bits")
# One environment (N = 1) with tau free takes ``_mural_single``: the same per-device arithmetic
# as ``_mural`` and the per-environment part in Python floats (a numpy call on a (1,) array
# costs a microsecond; the slot's answer is bit for bit the same). False: always ``_mural``,
# the reference the tests and benchmarks compare it with.
SINGLE_FAST_PATH = True
# A constraint counts as met when tau is within TAU_TOL of its bound (see _bounds).
TAU_TOL = 1e-12
# Division by zero and overflow to inf are part of the bound arithmetic (see _bounds).
_QUIET = dict(divide="ignore", invalid="ignore", over="ignore")
# Stacked in this order: E, p_h, P (the three the constraints use), then R.
_INPUTS = (("energy", "J"), ("harvest_power", "W"), ("tx_power", "W"), ("rate", "bit/s"))


# --------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------

def _device_powers(device, local: bool) -> tuple[float, float, float]:
    """(p_loc W, b_loc bit/s, P_m W) of a DeviceConfig; no local terms when offloading only."""
    try:
        f, c1 = float(device.cpu_frequency), float(device.cycles_per_bit)
        k, p = float(device.energy_coefficient), float(device.tx_power)
    except (AttributeError, TypeError, ValueError):
        raise ValueError(f"device: expected a DeviceConfig, got {type(device).__name__}") from None
    if local:
        return k * f ** 3 + 0.0, f / c1, p     # + 0.0: never -0.0 (see _bounds)
    return 0.0, 0.0, p


def _slot(slot_length) -> float:
    try:
        t = float(slot_length)
    except (TypeError, ValueError):
        t = float("nan")
    if not 0.0 < t < np.inf:
        raise ValueError(f"slot_length = {slot_length!r}: expected a finite number > 0 s")
    return t


def _as_float(name: str, x) -> np.ndarray:
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected an array of numbers, got {type(x).__name__}") from None


def _raise_bad(name: str, unit: str, a: np.ndarray, positive: bool = False) -> None:
    """Raise ValueError naming the first bad entry of ``a``, if there is one."""
    ok = np.isfinite(a) & ((a > 0) if positive else (a >= 0))
    if not ok.all():
        i = tuple(int(j) for j in np.argwhere(~ok)[0])
        where = f"[{', '.join(map(str, i))}]" if i else ""
        allowed = "(0, inf)" if positive else "[0, inf)"
        raise ValueError(f"{name}{where} = {a[i]!r}: expected a finite value in {allowed} "
                         f"{unit}")


def _stack_inputs(energy, harvest_power, rate, tx_power):
    """The four (N, M) inputs as one (4, N, M) float array [E, p_h, P, R].

    One min/max checks all inputs at once; the per-argument check runs only to name a bad one.
    Float64 arrays of one shape (what the environment and the nodes pass) are stacked in one
    call; anything else is converted argument by argument first.
    """
    arrays = (energy, harvest_power, tx_power, rate)
    shape = getattr(energy, "shape", None)
    if not all(type(a) is np.ndarray and a.dtype == np.float64 and a.shape == shape
               for a in arrays):
        arrays = [_as_float(name, v) for (name, _), v in zip(_INPUTS, arrays)]
        shape = arrays[0].shape
    if len(shape) not in (1, 2):
        raise ValueError(f"energy: expected shape (M,) or (N, M), got {shape}")
    for (name, _), a in zip(_INPUTS[1:], arrays[1:]):
        if a.shape != shape:
            raise ValueError(f"{name}: shape {a.shape} disagrees with energy's {shape}")
    n, m = (1, shape[0]) if len(shape) == 1 else shape
    x = np.concatenate(arrays).reshape(4, n, m)
    if x.size and not (x.min() >= 0.0 and x.max() < np.inf):  # NaN fails both comparisons
        for (name, unit), a in zip(_INPUTS, arrays):
            _raise_bad(name, unit, a)
    return x, shape


def _uav_power(uav_power, n: int) -> np.ndarray:
    if type(uav_power) is np.ndarray and uav_power.shape == (1,) == (n,) \
            and uav_power.dtype == np.float64 and 0.0 < uav_power.item() < np.inf:
        return uav_power   # one environment's (N,) float64 array, valid: nothing to convert
    u = _as_float("uav_power", uav_power)
    if u.ndim == 0:
        u = np.full(n, float(u))
    elif u.shape != (n,):
        raise ValueError(f"uav_power: expected a scalar or shape ({n},), got {u.shape}")
    if n and not (u.min() > 0.0 and u.max() < np.inf):
        _raise_bad("uav_power", "W", u, positive=True)
    return u


def _alpha_bool(alpha, shape, n: int, m: int) -> np.ndarray:
    a = np.asarray(alpha)
    if a.shape != shape:
        raise ValueError(f"alpha: shape {a.shape} disagrees with energy's {shape}")
    if a.dtype != np.bool_:
        a = _as_float("alpha", a)
        bad = (a != 0.0) & (a != 1.0)
        if bad.any():
            raise ValueError(f"alpha: expected only 0 or 1 (1 = type-1), got {a[bad][0]!r}")
        a = a != 0.0
    return a.reshape(n, m)


# --------------------------------------------------------------------------------------------
# Building blocks (all batched; shapes (N, M) unless said)
# --------------------------------------------------------------------------------------------

def _bounds(x, al, p_loc, T):
    """Per-device interval [lo, hi] of tau in [0, 1] for the types ``al`` (bool array, or a
    scalar for all devices), and the terms behind it (for ``_constraints``).

    Phase 1 (17a): ``d1 tau <= e`` with d1 = p_loc + P (type-1) or p_loc - p_h (type-2). As
    e >= 0, a negative d1 never binds (as a bound or as a shortfall): d1 is clipped at 0 and
    phase 1 only gives the upper bound e / d1. Whole slot (17b): ``+-(P + p_h) tau <= b1``, an
    upper bound g / tp for type-1 (g = e - d_hv) and a lower bound g / tp for type-2
    (g = d_off - e), tp = P + p_h.

    Division by zero is deliberate: the zeros here are +0, so x / +0 is +inf (no bound) for
    x > 0 on the side that is read, -inf (or +inf on the lower side: a bound that fails, lo > hi)
    for a failing constraint, and NaN (skipped by fmin/fmax) for x = 0; that is exactly "a tau
    <= b with a = 0 holds iff b >= 0". lo > hi marks an empty interval (a starved device).

    Every bound is relaxed by TAU_TOL (e by the factor 1 + TAU_TOL, g by TAU_TOL tp), so that
    the rounding of E / T cannot cut off a device that sits exactly at its limit (E = Theta_s,
    say); that costs at most TAU_TOL (P + p_h) T J.
    """
    E, ph, P = x[0], x[1], x[2]
    zero, one, tol, p_loc, per_slot = _bound_constants(p_loc, T, E.ndim)
    tp = ph + P
    tp += zero                                 # -0.0 inputs: make every zero +0 (see above)
    d1 = np.where(al, P, -ph)
    d1 += p_loc                                # p_loc is +0 or positive: d1 is never -0.0
    np.maximum(d1, zero, out=d1)
    e1, u = E * per_slot                       # E (1 + TAU_TOL) / T (e, relaxed) and E / T
    u -= p_loc
    u += tol * tp                              # e - p_loc, relaxed
    g = np.where(al, u + ph, P - u)
    r1 = g / tp
    hi = np.fmin(e1 / d1, one)
    np.fmin(hi, r1, out=hi, where=al)
    lo = np.fmax(r1, zero)
    np.copyto(lo, zero, where=al)
    return lo, hi, (d1, e1, g, tp)


_BOUND_CONSTANTS: dict = {}


def _bound_constants(p_loc: float, T: float, ndim: int):
    """_bounds' constants as float64 arrays (a Python float operand costs a conversion per
    call), the two per-slot factors stacked so that one multiplication gives both; the same
    values as the float expressions, so no bit changes."""
    key = (p_loc, T, ndim)
    hit = _BOUND_CONSTANTS.get(key)
    if hit is None:
        if len(_BOUND_CONSTANTS) >= 64:
            _BOUND_CONSTANTS.clear()
        per_slot = np.array(((1.0 + TAU_TOL) / T, 1.0 / T)).reshape((2,) + (1,) * ndim)
        hit = _BOUND_CONSTANTS[key] = (np.array(0.0), np.array(1.0), np.array(TAU_TOL),
                                       np.array(p_loc), per_slot)
    return hit


def _constraints(terms, al):
    """The constraints ``a tau <= b`` behind ``_bounds`` as (2, N, M) a, b: rows 17a, 17b."""
    d1, e1, g, tp = terms
    return np.stack((d1, np.where(al, tp, -tp))), np.stack((e1, np.where(al, g, -g)))


def _excess(tau, a, b):
    """Per-device shortfall sum over the rows of (a, b) of max(0, a tau - b), per unit time."""
    return np.maximum(a * tau[:, None] - b, 0.0).sum(0)


def _joint(lo, hi, starved):
    """The joint interval of the non-starved devices (all starved: [0, 1])."""
    ns = ~starved
    lower = np.maximum.reduce(lo, axis=-1, where=ns, initial=0.0)
    upper = np.minimum.reduce(hi, axis=-1, where=ns, initial=1.0)
    return lower, upper


# Per-device weights of (B.6) for type-1 and type-2: rows 2 alpha - 1 and 1 - alpha.
_W1 = np.array([1.0, 0.0])[:, None, None]
_W2 = np.array([-1.0, 1.0])[:, None, None]


def _abcd(al, x, uav, p_loc, b_loc):
    """A, B, C, D of (B.6): bits/s = A tau + B, power = C tau + D, each (N,).

    o_m = alpha tau + (1 - alpha)(1 - tau), so A = sum (2 alpha - 1) R, B = sum (b_loc +
    (1 - alpha) R), likewise C, D with P_m, plus the UAV power in D; every device counts,
    starved ones included. The sums are direct (no difference of two sums), so A keeps its
    precision when type-1 and type-2 capacities nearly balance.
    """
    m = x.shape[-1]
    # (x * w).sum, not np.vecdot: Jazzy's apt numpy (Docker image) is 1.26, without vecdot.
    g = (x[2:4, None] * np.where(al, _W1, _W2)).sum(axis=-1)   # [[C, D'], [A, B']]
    return g[1, 0], g[1, 1] + m * b_loc, g[0, 0], g[0, 1] + (m * p_loc + uav)


def _min_convex_shortfall(a, b, ns):
    """Argmin interval [t_lo, t_hi] over [0, 1] of S(t) = sum max(0, a tau - b) over the rows of
    the constraints a, b (K, n, M) of the non-starved devices ``ns`` (n, M).

    S is convex piecewise linear: its slope starts at s0 = sum of the negative a and rises by
    |a| at r = b / a. Sorting the r and a cumulative sum of |a| give the slope on every piece;
    the minimisers are where the slope changes sign: t_lo = the first r with right slope >= 0,
    t_hi = the last r with left slope <= 0. O(M log M) per environment, vectorised over them.
    """
    use = np.concatenate([ns] * a.shape[0], -1)
    a = np.concatenate(a, -1)
    b = np.concatenate(b, -1)
    k = a.shape[-1]
    w = np.where(use, np.abs(a), 0.0)
    r = np.where(w > 0.0, np.clip(b / a, 0.0, 1.0), 0.0)
    s0 = -np.where(a < 0.0, w, 0.0).sum(-1)
    order = np.argsort(r, axis=-1)
    rs = np.take_along_axis(r, order, -1)
    c = s0[:, None] + np.cumsum(np.take_along_axis(w, order, -1), axis=-1)
    n_neg = (s0 < 0.0) + (c < 0.0).sum(-1)   # slopes c_0 = s0, c_1..c_K; c_K >= 0 in exact math
    n_le = (s0 <= 0.0) + (c <= 0.0).sum(-1)
    rows = np.arange(a.shape[0])
    t_lo = np.where(n_neg > 0, rs[rows, np.clip(n_neg - 1, 0, k - 1)], 0.0)
    t_hi = np.where(n_le <= k, rs[rows, np.clip(n_le - 1, 0, k - 1)], 1.0)
    return t_lo, np.maximum(t_hi, t_lo)


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------

def device_types(energy, device, slot_length: float, *, local: bool = True) -> np.ndarray:
    """alpha* (13): 1 (type-1) iff E > Theta_s = (k f^3 + P) T; offloading only: Theta_s = P T.

    ``energy`` is the residual battery E_m^(t-1,r) in J, any shape; returns int8 of that shape.
    Theta_s uses the configured P_m (the device's power when it transmits), not the per-slot
    tx_power, which is 0 for a device without a target UAV.
    """
    e = _as_float("energy", energy)
    if e.size and not (e.min() >= 0.0 and e.max() < np.inf):
        _raise_bad("energy", "J", e)
    _device_powers(device, bool(local))   # a clear error for a bad DeviceConfig
    return (e > alpha_threshold(device, _slot(slot_length), bool(local))).astype(np.int8)


def schedule_devices(energy, harvest_power, rate, tx_power, uav_power, device,
                     slot_length: float, *, objective: str = "efficiency", local: bool = True,
                     tau_rule: str = "exact", fixed_tau: float | None = None,
                     alpha: np.ndarray | None = None) -> DeviceDecision:
    """One slot's device scheduling: alpha and tau for N environments x M devices.

    Inputs: ``energy`` (N, M) residual battery J; ``harvest_power`` (N, M) W = eps hhat P0, what a
    device harvests while it does not offload; ``rate`` (N, M) bit/s to its target UAV (0 without
    one); ``tx_power`` (N, M) W (P_m, or 0 without a target); ``uav_power`` (N,) W, the sum over
    UAVs of flight power + beta k_u f_u^3 (> 0; a scalar serves every environment). 1-D inputs
    of shape (M,) mean N = 1; the results are (1, M) / (1,) then.

    MURAL (``objective='efficiency'``, model.md section 6): alpha = alpha* (13) unless given;
    tau maximises f(tau) = (A tau + B) / (C tau + D) (B.6) over the joint feasible interval of
    the non-starved devices. D > 0 and C tau + D > 0 on [0, 1], so f is monotone with the sign
    of AD - BC (B.7): the upper end when AD - BC > 0, else the lower end (also when AD - BC = 0,
    where f is constant). ``tau_rule='theorem3'`` takes the upper end iff A > 0 (Theorem 3).
    ``theorem3_differs`` flags slots where the two rules pick different ends of a feasible
    interval longer than the tolerance (whichever rule is in use).

    A device whose two constraints admit no tau in [0, 1] is starved: it keeps its alpha, counts
    in the objective and is left out of the joint interval. If the others share no tau, tau
    minimises their total shortfall sum max(0, a tau - b) exactly (``_min_convex_shortfall``);
    among several minimisers it takes the end the tau rule prefers; ``infeasible`` is set.

    ``objective='bits'`` maximises the slot's bits T (A tau + B). With ``alpha`` given that is the
    problem above with C = 0, D = 1 (the end follows the sign of A). With ``alpha=None`` (SCR,
    model.md section 8) alpha is chosen too, per device and per tau, exactly: see ``_scr``
    (with alpha free a slot is never infeasible: tau = 0 and tau = 1 always work).

    ``fixed_tau`` (NSD: 0.5 with alpha all ones) fixes tau; alpha is as given, else alpha* (for
    objective='bits' without alpha, SCR's per-device choice at that tau). ``infeasible`` then
    means that tau lies outside [lower, upper], the shortfall is the one at that tau and
    ``theorem3_differs`` is False. ``tau_rule`` does not apply to SCR's free alpha.

    ``local=False`` (OO): no local bits and no local energy (p_loc = b_loc = 0; Theta_s = P T).
    Raises ValueError, naming the argument and the allowed range, on bad input.
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"objective = {objective!r}: expected one of {', '.join(OBJECTIVES)}")
    if tau_rule not in TAU_RULES:
        raise ValueError(f"tau_rule = {tau_rule!r}: expected one of {', '.join(TAU_RULES)}")
    fixed = None
    if fixed_tau is not None:
        try:
            fixed = float(fixed_tau)
        except (TypeError, ValueError):
            fixed = float("nan")
        if not 0.0 <= fixed <= 1.0:
            raise ValueError(f"fixed_tau = {fixed_tau!r}: expected None or a number in [0, 1]")
    local = bool(local)
    T = _slot(slot_length)
    p_loc, b_loc, _ = _device_powers(device, local)
    theta = alpha_threshold(device, T, local)   # Theta_s of alpha* (13)
    x, shape = _stack_inputs(energy, harvest_power, rate, tx_power)
    _, n, m = x.shape
    uav = _uav_power(uav_power, n)
    al = None if alpha is None else _alpha_bool(alpha, shape, n, m)
    # Divisions by zero and overflows to inf are part of the arithmetic (see _bounds);
    # the results never hold NaN.
    with np.errstate(**_QUIET):
        if objective == "bits" and al is None:
            return _scr(x, uav, p_loc, b_loc, theta, T, fixed, local)
        if n == 1 and m and fixed is None and SINGLE_FAST_PATH:
            decision = _mural_single(x, uav, al, p_loc, b_loc, theta, T, objective, tau_rule,
                                     local)
            if decision is not None:
                return decision
        return _mural(x, uav, al, p_loc, b_loc, theta, T, objective, tau_rule, fixed, local)


# --------------------------------------------------------------------------------------------
# MURAL: alpha* and tau* (model.md section 6)
# --------------------------------------------------------------------------------------------

def _mural(x, uav, al, p_loc, b_loc, theta, T, objective, tau_rule, fixed, local):
    """The efficiency (or bits) objective for a given or threshold alpha: see schedule_devices."""
    _, n, m = x.shape
    if al is None:
        al = x[0] > theta                     # alpha* (13)

    # This alpha's bounds per device, and the joint interval of the non-starved ones.
    lo, hi, terms = _bounds(x, al, p_loc, T)
    starved = lo > hi
    lower, upper = _joint(lo, hi, starved)

    A, B, C, D = _abcd(al, x, uav, p_loc, b_loc)
    if objective == "bits":                           # maximise A tau + B: C = 0, D = 1
        C, D = np.zeros(n), np.ones(n)
    up_exact = A * D > B * C                          # AD - BC > 0: f increasing, upper end
    up_thm3 = A > 0.0
    up = up_thm3 if tau_rule == "theorem3" else up_exact

    shortfall = np.zeros(n)
    if fixed is None:
        tau = np.where(up, upper, lower)
        infeasible = lower > upper
        # False where infeasible, or where the ends are apart by no more than the tolerance
        differs = (up_exact != up_thm3) & (upper > lower + 4 * TAU_TOL)
        if np.count_nonzero(infeasible):
            rows = np.flatnonzero(infeasible)
            ar, br = _constraints([v[rows] for v in terms], al[rows])
            ns = ~starved[rows]
            t_lo, t_hi = _min_convex_shortfall(ar, br, ns)
            tau[rows] = np.where(up[rows], t_hi, t_lo)
            shortfall[rows] = T * np.where(ns, _excess(tau[rows], ar, br), 0.0).sum(-1)
    else:
        tau = np.full(n, fixed)
        infeasible = ~((lower <= fixed) & (fixed <= upper))
        differs = np.zeros(n, dtype=bool)
        if np.count_nonzero(infeasible):
            excess = np.where(starved, 0.0, _excess(tau, *_constraints(terms, al))).sum(-1)
            shortfall = np.where(infeasible, T * excess, 0.0)

    value = A * tau + B                               # bits/s at tau
    if objective == "bits":
        value = value * T
    else:   # the power is at least the UAVs' (the max only undoes rounding when uav is tiny)
        value = value / np.maximum(C * tau + D, uav)
    return DeviceDecision(alpha=al.astype(np.int8), tau=tau, local=local, starved=starved,
                          n_starved=starved.sum(-1), infeasible=infeasible, shortfall=shortfall,
                          lower=lower, upper=upper, objective=value, theorem3_differs=differs)


def _mural_single(x, uav, al, p_loc, b_loc, theta, T, objective, tau_rule, local):
    """``_mural`` for one environment (x (4, 1, M)) and a free tau: the same per-device arrays
    (``_bounds``, ``_joint``, ``_abcd``'s sums), then the per-environment scalars in Python
    floats, which round as numpy's float64 does. None when the slot is infeasible: the batched
    ``_mural`` minimises the shortfall then."""
    if al is None:
        al = x[0] > theta                     # alpha* (13)
    lo, hi, _ = _bounds(x, al, p_loc, T)
    starved = lo > hi
    n_starved = np.count_nonzero(starved)
    if n_starved:
        lower, upper = _joint(lo, hi, starved)
        lower, upper = lower.item(), upper.item()
    else:   # _joint without its masks: the same maximum and minimum (lo >= 0 and hi <= 1)
        lower, upper = max(0.0, lo.max().item()), min(1.0, hi.min().item())
    if lower > upper:
        return None
    m = x.shape[-1]
    uav = uav.item()
    # _abcd's sums (the same (2, 2, 1, M) products summed over M), then its scalar terms
    (C, D), (A, B) = (x[2:4, None] * np.where(al, _W1, _W2)).sum(axis=-1)[..., 0].tolist()
    B = B + m * b_loc
    D = D + (m * p_loc + uav)
    if objective == "bits":                           # maximise A tau + B: C = 0, D = 1
        C, D = 0.0, 1.0
    up_exact = A * D > B * C                          # AD - BC > 0: f increasing, upper end
    up_thm3 = A > 0.0
    up = up_thm3 if tau_rule == "theorem3" else up_exact
    tau = upper if up else lower
    differs = up_exact != up_thm3 and upper > lower + 4 * TAU_TOL
    value = A * tau + B                               # bits/s at tau
    if objective == "bits":
        value = value * T
    else:   # the power is at least the UAVs' (as np.maximum: NaN stays)
        power = C * tau + D
        value = value / (power if not power < uav else uav)
    # the (1,) results as slices of one array per dtype (one allocation each)
    f = np.array((tau, 0.0, lower, upper, value))
    b = np.array((False, differs))
    return DeviceDecision(alpha=al.astype(np.int8), tau=f[0:1], local=local, starved=starved,
                          n_starved=np.array((n_starved,)),
                          infeasible=b[0:1], shortfall=f[1:2], lower=f[2:3], upper=f[3:4],
                          objective=f[4:5], theorem3_differs=b[1:2])


# --------------------------------------------------------------------------------------------
# SCR: alpha and tau that maximise the slot's bits (model.md section 8)
# --------------------------------------------------------------------------------------------

def _scr(x, uav, p_loc, b_loc, theta, T, fixed, local):
    """SCR's device side: maximise sum_m (b_loc + o_m R_m) T over tau and alpha, exactly.

    Departure from the original SCR, which learns tau with a DNN: this solves the same problem
    exactly. Device m may be type-1 on its interval I1 = [lo1, hi1] and type-2 on I2 = [lo2, hi2].
    It is starved when both are empty; a starved device keeps alpha* (13) and counts in the
    objective with it. The feasible set is F = intersection over the other devices of I1 u I2, a
    union of closed intervals. At tau in F each of them takes the feasible type with more bits
    (type-1 R tau, type-2 R (1 - tau); on ties alpha*). Between consecutive interval ends the
    feasible types are fixed and the bits are linear plus R max(tau, 1 - tau), i.e. convex, so
    the maximum lies at an interval end, 0 or 1: ``_scr_sweep`` evaluates all 4M + 2 candidates
    in O(M log M) with one sort per environment (ties: the smallest tau).

    F is never empty: type-1 at tau = 0 and type-2 at tau = 1 both mean "harvest and compute
    all slot long", which works iff E + p_h T >= p_loc T, and a device for which that fails has
    no feasible tau as either type (it is starved). So 0 and 1 always lie in F. Only rounding
    at exact limits could empty it; then tau is the candidate that the most devices can meet,
    each device takes its type of smaller shortfall (ties: more bits, then alpha*), and
    ``infeasible`` is set. lower/upper are the joint interval of the non-starved devices for the
    returned alpha.
    """
    _, n, m = x.shape
    rate = x[3]
    thr = x[0] > theta                       # alpha* (13)
    lo1, hi1, terms1 = _bounds(x, True, p_loc, T)
    lo2, hi2, terms2 = _bounds(x, False, p_loc, T)
    a1, b1 = _constraints(terms1, True)
    a2, b2 = _constraints(terms2, False)
    starved = (lo1 > hi1) & (lo2 > hi2)
    ns = ~starved
    # starved devices offload with alpha*: their bits/s change by +-R per unit of tau
    slope_starved = np.where(starved, np.where(thr, rate, -rate), 0.0).sum(-1)

    if fixed is None:
        tau = _scr_sweep(lo1, hi1, lo2, hi2, rate, ns, slope_starved)
    else:
        tau = np.full(n, fixed)

    # Per-device type at tau: a feasible type first, then more bits, then alpha*.
    t = tau[:, None]
    f1 = (lo1 <= t) & (t <= hi1)
    f2 = (lo2 <= t) & (t <= hi2)
    more1 = (rate > 0.0) & (t > 1.0 - t)
    more2 = (rate > 0.0) & (t < 1.0 - t)
    by_bits = np.where(more1, True, np.where(more2, False, thr))
    s1 = _excess(tau, a1, b1)
    s2 = _excess(tau, a2, b2)
    by_short = np.where(s1 < s2, True, np.where(s2 < s1, False, by_bits))
    al = np.where(f1 & f2, by_bits, np.where(f1, True, np.where(f2, False, by_short)))
    al = np.where(starved, thr, al)

    # Joint interval for that alpha; an empty own interval becomes [1, 0] to stay finite.
    lo = np.where(al, lo1, lo2)
    hi = np.where(al, hi1, hi2)
    empty = lo > hi
    lower, upper = _joint(np.where(empty, 1.0, lo), np.where(empty, 0.0, hi), starved)
    infeasible = ~((lower <= tau) & (tau <= upper))
    excess = np.where(al, s1, s2)
    shortfall = np.where(infeasible, T * np.where(ns, excess, 0.0).sum(-1), 0.0)

    A, B, _, _ = _abcd(al, x, uav, p_loc, b_loc)
    return DeviceDecision(alpha=al.astype(np.int8), tau=tau, local=local, starved=starved,
                          n_starved=starved.sum(-1), infeasible=infeasible, shortfall=shortfall,
                          lower=lower, upper=upper, objective=T * (A * tau + B),
                          theorem3_differs=np.zeros(n, dtype=bool))


def _scr_sweep(lo1, hi1, lo2, hi2, rate, ns, slope_starved):
    """The best candidate tau per row for SCR: the most bits among those that every non-starved
    device can meet (if rounding leaves none, among those that the most devices can meet).

    For a candidate t, with W_k(t) = sum of R over the non-starved devices whose I_k contains t
    (k = 1, 2, 12 where I12 = I1 n I2) and cov(t) = how many of them have a feasible type:
    bits/s(t) = t (W1 - W12) + (1 - t)(W2 - W12) + max(t, 1 - t) W12 + slope_starved t + const.
    One stable sort per row of [interval starts, candidates, interval ends] and cumulative sums
    give all of them: at equal positions starts come before a candidate and ends after it, so
    the closed intervals are counted exactly.
    """
    n, m = rate.shape
    lo12, hi12 = np.maximum(lo1, lo2), np.minimum(hi1, hi2)
    w1 = ns & (lo1 <= hi1)
    w2 = ns & (lo2 <= hi2)
    w12 = ns & (lo12 <= hi12)
    q = np.clip(np.concatenate((lo1, hi1, lo2, hi2, np.zeros((n, 1)), np.ones((n, 1))), -1),
                0.0, 1.0)
    nq = q.shape[1]
    pos = np.concatenate((lo1, lo2, lo12, q, hi1, hi2, hi12), -1)
    order = np.argsort(pos, axis=-1, kind="stable")
    k = pos.shape[1]
    where_q = np.empty_like(order)
    np.put_along_axis(where_q, order, np.broadcast_to(np.arange(k), order.shape), -1)
    where_q = where_q[:, 3 * m:3 * m + nq]       # sorted position of each candidate
    zq = np.zeros((n, nq))

    def at_candidates(c1, c2, c12):
        # weights of the starts; the ends carry the negatives; candidates carry nothing
        w = np.concatenate((c1, c2, c12, zq, -c1, -c2, -c12), -1)
        cum = np.cumsum(np.take_along_axis(w, order, -1), axis=-1)
        return np.take_along_axis(cum, where_q, -1)

    f1, f2, f12 = w1.astype(float), w2.astype(float), w12.astype(float)
    zero = np.zeros((n, m))
    cov = at_candidates(f1, f2, -f12)
    r12 = rate * f12
    only1 = at_candidates(rate * f1, zero, -r12)
    only2 = at_candidates(zero, rate * f2, -r12)
    both = at_candidates(zero, zero, r12)
    bits = (q * only1 + (1.0 - q) * only2 + np.maximum(q, 1.0 - q) * both
            + slope_starved[:, None] * q)
    most = cov.max(-1, keepdims=True)               # = the non-starved count where F is not empty
    best = np.argmax(np.where(cov > most - 0.5, bits, -np.inf), axis=-1)   # counts are exact
    return q[np.arange(n), best]
