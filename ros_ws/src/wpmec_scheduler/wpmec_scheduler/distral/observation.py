"""The egocentric observation of each UAV (model.md section 7), independent of M and of N_AP.

For UAV u in environment n, one float32 vector of ``observation_size(hp)`` entries:

1. own (7): x / side, y / side, energy / E_max, last beta, distance to the laser / side,
   energy / (10 slots of serving at loiter speed) clipped to 1, and 1 if the battery pays for one
   slot of serving at loiter speed, else 0. The last two resolve the low end of the battery where
   (10c) starts to fail: its 6.6 J threshold is 1.6 % of E_max, hard to read from energy / E_max
   alone, and the replay sees few such states;
2. global (3): this round's tau, the fraction of type-1 devices (alpha* = 1) and the mean device
   energy / E_m_max;
3. the other UAVs (5 each, ``max_uavs - 1`` slots, nearest first, zeros after the last): relative
   x and y / side, energy / E_max, last beta, and 1 (present);
4. the devices on an egocentric log-polar grid: ``rings`` distance rings (outer radii ring_base,
   2 ring_base, 4 ring_base, ..., the last one unbounded) x 8 sectors centred on the 8 headings
   of the action table (east, north-east, ...), 3 channels per cell: the fraction of all devices
   in the cell, their mean energy / E_m_max and their fraction of type-1 devices (0 when empty).

With ``service_features`` (a switch, not in the paper) two blocks follow the grid:

5. own service quality q (17): q at its position, the mean over the devices of the uplink rate
   log2(1 + P_m h / delta^2) with h of (2) from there, divided by the rate at zero horizontal
   distance (so in (0, 1]); then for moves 1-16 of the action table (destinations clamped to the
   area as waypoints are) the relative gain SERVICE_GAIN_SCALE (q_move / q - 1);
6. each other UAV's relative gain SERVICE_GAIN_SCALE (q_j / q - 1) at its position, in the
   others' order, zeros after the last.

With ``coverage_features`` (a switch, not in the paper) one more block follows:

7. coverage (17): for its position and each of its 16 move destinations, the mean over the
   devices of max(0, r_dest - r_best) divided by the mean of r at its position, where r_best is
   a device's best uplink rate from the others known to serve (the UAVs shown with beta 1 and
   present flag 1: with others_beta=sequential, those that chose to serve earlier in this round).
   1 at its position when nobody is known to serve; near 0 when a better-placed UAV serves.

With ``model_prior = "alone"`` (a switch, not in the paper; prior.py) the last block follows:

8. the model prior (34 + max_uavs - 1): the exact one-step gain G_u(s, a) of each of the UAV's
   34 actions (the slot run by the slot model with it alone acting, the others charging and
   loitering, in reward units), then each other UAV's best gain in the others' order, zeros
   after the last. Q_u adds the first 34 to its output (networks.py).

Why block 7: a device offloads to its best serving UAV, so a second server adds only the devices it
reaches better than the first. Whether to serve as well is the comparison of that increment with
the computing power it costs, and an MLP would otherwise have to take a max over the others'
slots, masked by their beta and flag, of rates it never sees. Like block 5 it is geometry and the
others' shown choices only.

The gains are relative and scaled because they are small: a 25 m move changes q by 1-3 %, the
UAVs' positions differ by a few per cent more, and those differences decide the slot.

Why: a device offloads to the serving UAV with the best channel, and with one server (what the
strong policies converge to) the slot's bits follow that server's position on a log scale. The
grid shows each UAV its own neighbourhood only, so "am I better placed to serve than the others"
and "which move brings me closer to the devices that matter" are comparisons across positions
that an MLP must otherwise learn from cell counts and relative coordinates. These are geometry
alone (no tau, no energies, no accounting): what a UAV could compute from the state it observes.

Why this grid rather than an absolute 8 x 8 one: it is translation-invariant, so UAVs at
different places see the same picture of the same neighbourhood and the shared pi0 can really be
shared; its sectors line up with the move actions, so "devices to the north-east" and "fly
north-east" are the same index; and its rings are logarithmic like the channel (2), whose gain
changes with the relative, not the absolute, change of distance: fine near the UAV, coarse far
away. What the grid loses, the area border and the laser, comes back through own x, y and the
laser distance. Counts are fractions of M, so M can change; APs enter only through what they do
to the devices (their energy and alpha*).

Fully vectorised over the batch (N, U, M): one ``bincount`` builds every grid, no Python loop
over devices or UAVs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.physics import DeviceDecision, ObservedState

from ..actions import MOVE_OFFSETS, NUM_MOVES
from .config import DistralConfig
from .prior import prior_block, prior_size

SECTORS = 8
OWN_FEATURES = 7
GLOBAL_FEATURES = 3
OTHER_FEATURES = 5
CELL_CHANNELS = 3
SERVICE_GAIN_SCALE = 20.0   # relative gains of about 1-7 % read as 0.2-1.4


def observation_size(hp: DistralConfig) -> int:
    """Length of one UAV's observation vector."""
    return prior_column(hp) + prior_size(hp)


def prior_column(hp: DistralConfig) -> int:
    """Index of the first entry of the model prior's block (block 8), the last one."""
    return coverage_column(hp) + (NUM_MOVES if hp.coverage_features else 0)


def coverage_column(hp: DistralConfig) -> int:
    """Index of the first entry of the coverage block (block 7), the length of the rest."""
    service = (NUM_MOVES + hp.max_uavs - 1) if hp.service_features else 0
    return (OWN_FEATURES + GLOBAL_FEATURES + OTHER_FEATURES * (hp.max_uavs - 1)
            + CELL_CHANNELS * hp.rings * SECTORS + service)


@dataclass
class Encoding:
    """What ``show_others`` needs of an ``encode_with_order`` call: the others' order (N, U,
    U - 1), nearest first, and, with coverage features, every UAV's uplink rates (N, U, 17, M)
    from its 17 destinations to the devices, the block's first column and which UAVs the block
    now counts as known servers (N, U), so that only environments where that changed are
    recomputed (a UAV that decides not to serve changes nothing)."""
    order: np.ndarray
    rates: np.ndarray | None = None
    coverage_at: int = 0
    known: np.ndarray | None = None


def reference_snr(cfg: WpmecConfig) -> float:
    """P_m beta_0 / delta^2: a device's uplink SNR at unit distance (h = beta_0 / d^2)."""
    ch = cfg.channel
    return cfg.device.tx_power * ch.reference_gain / ch.noise_power


def uplink_rates(device_xy: np.ndarray, points: np.ndarray, cfg: WpmecConfig) -> np.ndarray:
    """The devices' uplink rates log2(1 + P_m h / delta^2) from each point: ``device_xy``
    (N, M, 2), ``points`` (N, ..., 2) -> (N, ..., M)."""
    snr0, h2 = reference_snr(cfg), cfg.world.uav_altitude ** 2
    lead = points.shape[1:-1]
    p = points.reshape(points.shape[0], -1, 1, 2)                          # (N, K, 1, 2)
    d = device_xy[:, None, :, :] - p                                        # (N, K, M, 2)
    rate = np.log2(1.0 + snr0 / (d[..., 0] ** 2 + d[..., 1] ** 2 + h2))
    return rate.reshape((points.shape[0],) + lead + (device_xy.shape[1],))


def zero_distance_rate(cfg: WpmecConfig) -> float:
    """The uplink rate at zero horizontal distance, the unit of ``service_quality``."""
    return float(np.log2(1.0 + reference_snr(cfg) / cfg.world.uav_altitude ** 2))


def service_quality(device_xy: np.ndarray, points: np.ndarray, cfg: WpmecConfig) -> np.ndarray:
    """Mean over the devices of the uplink rate from each point, as a fraction of the rate at
    zero horizontal distance: ``device_xy`` (N, M, 2), ``points`` (N, ..., 2) -> (N, ...)."""
    return uplink_rates(device_xy, points, cfg).mean(axis=-1) / zero_distance_rate(cfg)


def known_servers(shown_beta: np.ndarray, undecided) -> np.ndarray:
    """(N, U): the UAVs shown with beta 1 and present flag 1 (``undecided``: None, (U,) or
    (N, U), as ``encode`` takes it)."""
    known = np.asarray(shown_beta) == 1
    if undecided is not None:
        known = known & ~np.broadcast_to(np.asarray(undecided, dtype=bool), known.shape)
    return known


def coverage(rates: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Block 7 for every UAV: ``rates`` (N, U, 17, M) from ``uplink_rates`` at the 17
    destinations, ``known`` (N, U) from ``known_servers`` -> (N, U, 17)."""
    u = known.shape[1]
    here = rates[:, :, 0, :]                                                # (N, U, M)
    served = np.where(known[:, :, None], here, 0.0)                         # rates are > 0
    # for viewer i the best known server j != i: (N, i, j, M) with j = i masked out
    others = np.where(np.eye(u, dtype=bool)[None, :, :, None], 0.0, served[:, None, :, :])
    best = others.max(axis=2)                                               # (N, U, M)
    added = np.maximum(rates - best[:, :, None, :], 0.0).mean(axis=-1)     # (N, U, 17)
    return added / here.mean(axis=-1)[..., None]


def ring_edges(hp: DistralConfig) -> np.ndarray:
    """Inner radii of the rings: 0, base, 2 base, 4 base, ... (the last ring is unbounded)."""
    return np.concatenate([[0.0], hp.ring_base * 2.0 ** np.arange(hp.rings - 1)])


def encode(state: ObservedState, devices: DeviceDecision, cfg: WpmecConfig,
           hp: DistralConfig, others_beta: np.ndarray | None = None,
           undecided: np.ndarray | None = None) -> np.ndarray:
    """(N, U, observation_size) float32 observations of every UAV of every environment.

    ``others_beta`` (N, U): the beta shown for each UAV in the others' block (default: the
    state's last beta; ``DistralConfig.others_beta``); ``undecided`` (U,) bool: those UAVs' present
    flag is 0.5 instead of 1 (sequential decisions: not yet decided this round)."""
    return encode_with_order(state, devices, cfg, hp, others_beta, undecided)[0]


def show_others(obs: np.ndarray, enc: Encoding, others_beta: np.ndarray,
                undecided: np.ndarray) -> None:
    """Rewrite, in place, the beta and present columns of the others' block of ``obs`` (from
    ``encode_with_order``, whose ``Encoding`` it takes), and the coverage block if there is one,
    as ``encode`` would write them for ``others_beta`` and ``undecided`` ((U,) or, one row per
    environment, (N, U)): the same floats, without recomputing the rest (the sequential
    decisions change only these columns from one UAV to the next)."""
    n, u = others_beta.shape
    if u < 2:
        return
    order = enc.order
    if enc.rates is not None:
        known = known_servers(others_beta, undecided)
        changed = np.flatnonzero((known != enc.known).any(axis=1))
        if changed.size:   # per environment the same floats as all of them at once
            obs[changed, :, enc.coverage_at:enc.coverage_at + NUM_MOVES] = coverage(
                enc.rates[changed], known[changed])
            enc.known = known
    cols = OWN_FEATURES + GLOBAL_FEATURES + OTHER_FEATURES * np.arange(u - 1)
    rows = np.arange(n)[:, None, None]   # row n of order indexes environment n's UAVs
    obs[..., cols + 3] = np.asarray(others_beta, dtype=np.float64)[rows, order]
    flag = np.broadcast_to(np.where(np.asarray(undecided, dtype=bool), 0.5, 1.0), (n, u))
    obs[..., cols + 4] = flag[rows, order]


def encode_with_order(state: ObservedState, devices: DeviceDecision, cfg: WpmecConfig,
                      hp: DistralConfig, others_beta: np.ndarray | None = None,
                      undecided: np.ndarray | None = None) -> tuple[np.ndarray, Encoding]:
    """``encode``'s observations and what ``show_others`` needs to rewrite the parts that
    depend on the others' shown beta (``Encoding``)."""
    n, u = state.uav_energy.shape
    m = state.device_energy.shape[1]
    if u > hp.max_uavs:
        raise ValueError(f"U = {u} UAVs but the observation has room for max_uavs = "
                         f"{hp.max_uavs}; train with a larger max_uavs")
    side = cfg.world.area_side
    e_max = cfg.uav.battery_capacity
    uav_xy, uav_e = state.uav_xy, state.uav_energy
    beta = state.uav_beta.astype(np.float64)
    dev_e = state.device_energy / cfg.device.battery_capacity              # (N, M)
    alpha = np.asarray(devices.alpha, dtype=np.float64)                    # (N, M)
    tau = np.asarray(devices.tau, dtype=np.float64)                        # (N,)

    # 1. own
    lx, ly, _ = cfg.world.laser_position
    laser_d = np.hypot(uav_xy[..., 0] - lx, uav_xy[..., 1] - ly) / side
    p_cpu = cfg.uav.energy_coefficient * cfg.uav.cpu_frequency ** 3
    v = cfg.uav.min_power_speed
    serve_slot = cfg.world.slot_length * (cfg.uav.zeta1 * v ** 3 + cfg.uav.zeta2 / v + p_cpu)
    own = np.stack([uav_xy[..., 0] / side, uav_xy[..., 1] / side, uav_e / e_max, beta, laser_d,
                    np.minimum(uav_e / (10.0 * serve_slot), 1.0),
                    (uav_e >= serve_slot).astype(np.float64)], axis=-1)      # (N, U, 7)

    # 2. global
    glob = np.stack([tau, alpha.mean(axis=1), dev_e.mean(axis=1)], axis=-1)  # (N, 3)
    glob = np.broadcast_to(glob[:, None, :], (n, u, GLOBAL_FEATURES))

    # 3. the other UAVs, nearest first, padded to max_uavs - 1
    rel = uav_xy[:, None, :, :] - uav_xy[:, :, None, :]                    # (N, U, U, 2): j - i
    dist = np.hypot(rel[..., 0], rel[..., 1])
    dist = np.where(np.eye(u, dtype=bool)[None], np.inf, dist)              # self last
    order = np.argsort(dist, axis=-1, kind="stable")[..., : u - 1]          # (N, U, U-1)
    env_i = np.arange(n)[:, None, None]
    uav_i = np.arange(u)[None, :, None]
    pair = lambda a: a[env_i, uav_i, order]      # (N, U, U) per pair -> the others' order  # noqa: E731
    per_uav = lambda a: a[env_i, order]          # (N, U) per UAV j -> the others' order  # noqa: E731
    shown = beta if others_beta is None else np.asarray(others_beta, dtype=np.float64)
    if undecided is None:
        present = np.ones((n, u, u - 1))
    else:
        flag = np.where(np.asarray(undecided, dtype=bool), 0.5, 1.0)
        present = np.broadcast_to(flag, (n, u))[env_i, order]
    others = np.stack([pair(rel[..., 0]) / side, pair(rel[..., 1]) / side,
                       per_uav(uav_e / e_max), per_uav(shown), present],
                      axis=-1)                                              # (N, U, U-1, 5)
    pad = np.zeros((n, u, hp.max_uavs - u, OTHER_FEATURES))
    others = np.concatenate([others, pad], axis=2).reshape(n, u, -1)

    # 4. the devices on the log-polar grid, one bincount for the whole batch
    d = state.device_xy[:, None, :, :] - uav_xy[:, :, None, :]              # (N, U, M, 2)
    r = np.hypot(d[..., 0], d[..., 1])
    angle = np.arctan2(d[..., 1], d[..., 0])
    sector = np.floor(angle / (2 * np.pi / SECTORS) + 0.5).astype(np.int64) % SECTORS
    ring = np.searchsorted(ring_edges(hp), r, side="right") - 1             # 0 .. rings-1
    cells = hp.rings * SECTORS
    flat = (np.arange(n * u).reshape(n, u, 1) * cells + ring * SECTORS + sector).ravel()
    size = n * u * cells
    count = np.bincount(flat, minlength=size)
    e_sum = np.bincount(flat, weights=np.broadcast_to(dev_e[:, None, :], (n, u, m)).ravel(),
                        minlength=size)
    a_sum = np.bincount(flat, weights=np.broadcast_to(alpha[:, None, :], (n, u, m)).ravel(),
                        minlength=size)
    safe = np.maximum(count, 1)
    grid = np.stack([count / m, e_sum / safe, a_sum / safe], axis=-1).reshape(n, u, -1)

    blocks = [own, glob, others, grid]
    rates = None
    if hp.service_features or hp.coverage_features:
        side_xy = np.array([side, side])
        dest = np.clip(uav_xy[:, :, None, :] + MOVE_OFFSETS[None, None], 0.0, side_xy)
        rates = uplink_rates(state.device_xy, dest, cfg)                    # (N, U, 17, M)
    if hp.service_features:
        q = rates.mean(axis=-1) / zero_distance_rate(cfg)                  # (N, U, 17)
        q_own = q[..., :1]
        gain = lambda x: SERVICE_GAIN_SCALE * (x / q_own - 1.0)            # noqa: E731
        q_others = per_uav(q[..., 0])                                       # (N, U, U-1)
        blocks += [q_own, gain(q[..., 1:]), gain(q_others), np.zeros((n, u, hp.max_uavs - u))]
    enc = Encoding(order)
    if hp.coverage_features:
        known = known_servers(shown, undecided)
        blocks.append(coverage(rates, known))
        enc = Encoding(order, rates, coverage_column(hp), known)
    if hp.model_prior != "none":
        blocks.append(prior_block(state, cfg, hp, order))
    return np.concatenate(blocks, axis=-1).astype(np.float32), enc
