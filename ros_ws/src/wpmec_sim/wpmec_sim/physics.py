"""The WPMEC physics core (``shared/docs/model.md`` sections 1-5), numpy only, no ROS.

Everything is vectorised over a batch of N independent environments, M devices and U UAVs: one
code path serves N = 1 and N = 64. Each environment draws from its own ``numpy.random.Generator``
seeded by its scenario seed, so member i of a batch is bit-for-bit the single run with seed i.

The slot (section 5) is split in two calls so that schedulers can look at a slot before it runs:
``plan_slot`` flies the UAVs to their clamped waypoints and computes the channels and powers the
device scheduler needs; ``apply_slot`` does the device and UAV accounting with energy causality,
the efficiency and the energy audit, and moves the devices.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from .config import WpmecConfig

# Device headings on the street grid: +x, +y, -x, -y (left turn = +1 mod 4).
_HEADING_X = np.array([1.0, 0.0, -1.0, 0.0])
_HEADING_Y = np.array([0.0, 1.0, 0.0, -1.0])


@dataclass
class WorldState:
    """The state at the start of a slot, batched: arrays lead with the environment axis N."""
    slot: int                   # index of the next slot to run (0 before the first)
    device_xy: np.ndarray       # (N, M, 2) m, always on a street
    device_heading: np.ndarray  # (N, M) int8 in 0..3
    device_energy: np.ndarray   # (N, M) J, residual E_m^(t-1,r)
    ap_gain: np.ndarray         # (N, M) hhat_m at the current device positions
    uav_xy: np.ndarray          # (N, U, 2) m, q_u^(t-1) (altitude H)
    uav_energy: np.ndarray      # (N, U) J
    uav_beta: np.ndarray        # (N, U) int8, last slot's (effective) beta
    ap_xyz: np.ndarray          # (N, N_AP, 3) m

    @property
    def num_envs(self) -> int:
        return self.device_energy.shape[0]

    def copy(self) -> "WorldState":
        return replace(self, **{f.name: np.copy(getattr(self, f.name))
                                for f in fields(self) if f.name != "slot"})

    def select(self, index) -> "WorldState":
        """The sub-batch of environments ``index`` (an int keeps the batch axis)."""
        idx = [index] if isinstance(index, (int, np.integer)) else index
        return replace(self, **{f.name: np.copy(getattr(self, f.name)[idx])
                                for f in fields(self) if f.name != "slot"})


@dataclass
class UavDecision:
    """What each UAV does this slot: beta (1 serve, 0 charge) and its waypoint (x, y)."""
    beta: np.ndarray      # (N, U) 0/1
    waypoint: np.ndarray  # (N, U, 2) m


@dataclass
class DeviceDecision:
    """The device schedule of a slot: alpha per device, tau per environment."""
    alpha: np.ndarray     # (N, M) 0/1
    tau: np.ndarray       # (N,) in [0, 1]
    local: bool = True    # False: offloading only (no local computing, the OO baseline)
    n_starved: np.ndarray | None = None    # (N,) devices the scheduler could not satisfy
    infeasible: np.ndarray | None = None   # (N,) the schedule violates some constraint


@dataclass
class SlotPlan:
    """A slot after the flight and before the accounting: what the device scheduler needs."""
    uav_xy: np.ndarray         # (N, U, 2) q_u^t after clamping
    airspeed: np.ndarray       # (N, U) m/s (at least the loiter speed v*)
    flight_power: np.ndarray   # (N, U) W
    beta: np.ndarray           # (N, U) the requested beta
    uav_power: np.ndarray      # (N,) W: flight + beta * k_u f_u^3 summed over UAVs
    rate: np.ndarray           # (N, M) bit/s to the best type-1 UAV, 0 without one
    target: np.ndarray         # (N, M) int, index of that UAV, -1 without one
    tx_power: np.ndarray       # (N, M) W: P_m where the device has a target, else 0
    harvest_power: np.ndarray  # (N, M) W: eps * hhat * P0


@dataclass
class SlotRecord:
    """Per-slot record of every environment, shape (N,) unless noted (model.md section 5)."""
    slot: int
    bits_local: np.ndarray
    bits_offloaded: np.ndarray
    bits: np.ndarray
    energy_devices: np.ndarray     # consumed, J
    energy_uavs: np.ndarray        # consumed, J
    energy: np.ndarray
    efficiency: np.ndarray         # eta_t, bit/J (9)
    harvested_devices: np.ndarray
    harvested_uavs: np.ndarray
    wasted_devices: np.ndarray     # harvest that did not fit in the battery
    wasted_uavs: np.ndarray
    uav_violation: np.ndarray      # (N, U) bool: (10c) failed for the requested beta
    uav_violations: np.ndarray     # (N,) count
    uav_unpaid: np.ndarray         # (N,) J a charging UAV could not pay even with its harvest
    device_shortfalls: np.ndarray  # (N,) devices that ran a phase at a fraction (battery empty)
    tau: np.ndarray
    n_type1_devices: np.ndarray
    n_type2_devices: np.ndarray
    n_type1_uavs: np.ndarray       # effective (after forced charging)
    n_type2_uavs: np.ndarray
    audit_error: np.ndarray        # relative error of the energy books
    beta: np.ndarray               # (N, U) effective beta
    uav_xy: np.ndarray             # (N, U, 2) positions flown to

    def env(self, i: int) -> dict:
        """The record of environment i as plain Python numbers (JSON-ready)."""
        out = {"slot": self.slot}
        for f in fields(self):
            if f.name == "slot":
                continue
            v = getattr(self, f.name)[i]
            out[f.name] = v.tolist() if np.ndim(v) else v.item()
        return out


# --------------------------------------------------------------------------------------------
# Channels and powers (model.md sections 2-4)
# --------------------------------------------------------------------------------------------

def uav_device_gain(uav_xy, device_xy, cfg: WpmecConfig):
    """h_mu = xi0 / (H^2 + ||q_u - q_m||^2) (2), shape (N, M, U)."""
    d = device_xy[:, :, None, :] - uav_xy[:, None, :, :]
    d2 = d[..., 0] ** 2 + d[..., 1] ** 2
    return cfg.channel.reference_gain / (cfg.world.uav_altitude ** 2 + d2)


def uplink_rate(gain, cfg: WpmecConfig):
    """R = B log2(1 + P_m h / delta^2)."""
    ch = cfg.channel
    return ch.bandwidth * np.log2(1.0 + cfg.device.tx_power * gain / ch.noise_power)


def ap_gain(device_xy, ap_xyz, cfg: WpmecConfig):
    """hhat_m = sum_n g0 d_mn^-kappa over the APs, with d the 3-D distance (3); shape (N, M)."""
    dx = device_xy[:, :, None, 0] - ap_xyz[:, None, :, 0]
    dy = device_xy[:, :, None, 1] - ap_xyz[:, None, :, 1]
    d2 = dx * dx + dy * dy + ap_xyz[:, None, :, 2] ** 2
    kappa = cfg.channel.ap_path_loss_exponent
    per_ap = d2 ** (-0.5 * kappa) if kappa != 2.0 else 1.0 / d2
    return cfg.channel.ap_gain * per_ap.sum(axis=2)


def laser_gain(uav_xy, cfg: WpmecConfig):
    """g_ua = G theta exp(-phi d) / (F + nu d)^2 (6), d the 3-D distance to the emitter."""
    ch = cfg.channel
    lx, ly, lz = cfg.world.laser_position
    dz = cfg.world.uav_altitude - lz
    d = np.sqrt((uav_xy[..., 0] - lx) ** 2 + (uav_xy[..., 1] - ly) ** 2 + dz * dz)
    return (ch.laser_aperture * ch.laser_optical_efficiency * np.exp(-ch.laser_attenuation * d)
            / (ch.laser_beam_size + ch.laser_divergence * d) ** 2)


def flight_power(airspeed, cfg: WpmecConfig):
    """P_f(v) = zeta1 v^3 + zeta2 / v (7)."""
    return cfg.uav.zeta1 * airspeed ** 3 + cfg.uav.zeta2 / airspeed


def airspeed_of(displacement, cfg: WpmecConfig):
    """A fixed wing cannot hover: v = max(||dq|| / T, v*) (model.md section 4)."""
    return np.maximum(displacement / cfg.world.slot_length, cfg.uav.min_power_speed)


def clamp_waypoints(uav_xy, waypoint, cfg: WpmecConfig):
    """Clamp waypoints to the area, then the displacement to max_speed * T."""
    side = cfg.world.area_side
    target = np.clip(waypoint, 0.0, side)
    delta = target - uav_xy
    dist = np.sqrt(delta[..., 0] ** 2 + delta[..., 1] ** 2)
    reach = cfg.uav.max_speed * cfg.world.slot_length
    scale = np.where(dist > reach, reach / np.maximum(dist, 1e-300), 1.0)
    new_xy = uav_xy + delta * scale[..., None]
    return np.clip(new_xy, 0.0, side), np.minimum(dist, reach)


def _best_type1(gain, beta):
    """Index of the best type-1 UAV per device (-1 where none serves) and its gain."""
    serving = beta.astype(bool)[:, None, :]
    masked = np.where(serving, gain, -1.0)
    target = masked.argmax(axis=2)
    best = np.take_along_axis(masked, target[..., None], axis=2)[..., 0]
    has = best >= 0.0
    return np.where(has, target, -1), np.where(has, best, 0.0)


def plan_slot(state: WorldState, decision: UavDecision, cfg: WpmecConfig) -> SlotPlan:
    """Fly the UAVs to their (clamped) waypoints and compute the slot's channels and powers."""
    beta = np.asarray(decision.beta, dtype=np.int8)
    uav_xy, dist = clamp_waypoints(state.uav_xy, np.asarray(decision.waypoint, dtype=float), cfg)
    speed = airspeed_of(dist, cfg)
    p_fly = flight_power(speed, cfg)
    p_cpu = cfg.uav.energy_coefficient * cfg.uav.cpu_frequency ** 3
    uav_power = (p_fly + beta * p_cpu).sum(axis=1)
    rate, target, tx = _device_links(state.device_xy, uav_xy, beta, cfg)
    dev = cfg.device
    harvest = dev.harvest_efficiency * cfg.channel.ap_power * state.ap_gain
    return SlotPlan(uav_xy=uav_xy, airspeed=speed, flight_power=p_fly, beta=beta,
                    uav_power=uav_power, rate=rate, target=target, tx_power=tx,
                    harvest_power=harvest)


def _device_links(device_xy, uav_xy, beta, cfg):
    gain = uav_device_gain(uav_xy, device_xy, cfg)
    target, best = _best_type1(gain, beta)
    has = target >= 0
    rate = np.where(has, uplink_rate(best, cfg), 0.0)
    tx = np.where(has, cfg.device.tx_power, 0.0)
    return rate, target, tx


# --------------------------------------------------------------------------------------------
# Accounting (model.md sections 3-5)
# --------------------------------------------------------------------------------------------

def _phase(energy, consume, harvest, capacity):
    """One phase with energy causality: pay what battery + harvest allow; clip to capacity.

    Returns (fraction run, energy after, consumed, wasted). Activities run at the fraction the
    device can pay for, so its bits shrink with it.
    """
    available = energy + harvest
    short = consume > available
    frac = np.where(short, available / np.where(short, consume, 1.0), 1.0)
    consumed = np.where(short, available, consume)
    after = np.maximum(energy + harvest - consumed, 0.0)
    wasted = np.maximum(after - capacity, 0.0)
    return frac, after - wasted, consumed, wasted


def apply_slot(state: WorldState, plan: SlotPlan, devices: DeviceDecision, cfg: WpmecConfig,
               rngs: list[np.random.Generator]) -> tuple[WorldState, SlotRecord]:
    """Run one slot (steps 3-6 of model.md section 5) and return the next state and the record.

    The simulator is the ground truth: whatever it was told, energy causality holds. A UAV asked
    to serve that cannot pay for flight + computing is forced to charge (a violation of (10c)).
    """
    T = cfg.world.slot_length
    dev, uav = cfg.device, cfg.uav

    # UAVs: forced charging where the requested beta cannot be paid.
    p_cpu = uav.energy_coefficient * uav.cpu_frequency ** 3
    serve_cost = T * (plan.flight_power + p_cpu)
    violation = (plan.beta == 1) & (state.uav_energy < serve_cost)
    beta = np.where(violation, 0, plan.beta).astype(np.int8)
    uav_harvest = (1 - beta) * uav.laser_efficiency * cfg.channel.laser_power * T \
        * laser_gain(plan.uav_xy, cfg)
    uav_demand = T * plan.flight_power + beta * T * p_cpu
    uav_avail = state.uav_energy + uav_harvest
    uav_paid = np.minimum(uav_demand, uav_avail)
    uav_unpaid = uav_demand - uav_paid
    uav_after = np.maximum(uav_avail - uav_paid, 0.0)
    uav_wasted = np.maximum(uav_after - uav.battery_capacity, 0.0)
    uav_after = uav_after - uav_wasted

    if violation.any():  # targets change where a serving UAV was forced to charge
        rate, _, tx = _device_links(state.device_xy, plan.uav_xy, beta, cfg)
    else:
        rate, tx = plan.rate, plan.tx_power

    # Devices, phase by phase: off_k = 1 where the device offloads in phase k.
    alpha = np.asarray(devices.alpha, dtype=np.int8)
    tau = np.asarray(devices.tau, dtype=float)
    p_loc = dev.energy_coefficient * dev.cpu_frequency ** 3 if devices.local else 0.0
    b_loc = dev.cpu_frequency / dev.cycles_per_bit if devices.local else 0.0
    energy = state.device_energy
    durations = (tau[:, None] * T, (1.0 - tau[:, None]) * T)
    offloading = (alpha == 1, alpha == 0)
    bits_local = bits_off = consumed = harvested = wasted = 0.0
    shortfall = np.zeros(alpha.shape, dtype=bool)
    for dur, off in zip(durations, offloading):
        consume = (p_loc + np.where(off, tx, 0.0)) * dur
        harvest = np.where(off, 0.0, plan.harvest_power) * dur
        frac, energy, used, lost = _phase(energy, consume, harvest, dev.battery_capacity)
        shortfall |= frac < 1.0
        bits_local = bits_local + frac * b_loc * dur
        bits_off = bits_off + np.where(off, frac * rate * dur, 0.0)
        consumed = consumed + used
        harvested = harvested + harvest
        wasted = wasted + lost

    e_dev = consumed.sum(axis=1)
    e_uav = uav_paid.sum(axis=1)
    bits_l = bits_local.sum(axis=1) if np.ndim(bits_local) else np.zeros(state.num_envs)
    bits_o = bits_off.sum(axis=1)
    total_e = e_dev + e_uav
    bits = bits_l + bits_o
    efficiency = np.where(total_e > 0, bits / np.where(total_e > 0, total_e, 1.0), 0.0)

    h_dev, h_uav = harvested.sum(axis=1), uav_harvest.sum(axis=1)
    w_dev, w_uav = wasted.sum(axis=1), uav_wasted.sum(axis=1)
    before = state.device_energy.sum(axis=1) + state.uav_energy.sum(axis=1)
    after = energy.sum(axis=1) + uav_after.sum(axis=1)
    lhs = before + h_dev + h_uav
    rhs = after + total_e + w_dev + w_uav
    audit = np.abs(lhs - rhs) / np.maximum(np.abs(lhs), 1e-12)

    n_t1 = alpha.sum(axis=1)
    u_t1 = beta.sum(axis=1)
    record = SlotRecord(
        slot=state.slot, bits_local=bits_l, bits_offloaded=bits_o, bits=bits,
        energy_devices=e_dev, energy_uavs=e_uav, energy=total_e, efficiency=efficiency,
        harvested_devices=h_dev, harvested_uavs=h_uav, wasted_devices=w_dev, wasted_uavs=w_uav,
        uav_violation=violation, uav_violations=violation.sum(axis=1),
        uav_unpaid=uav_unpaid.sum(axis=1), device_shortfalls=shortfall.sum(axis=1),
        tau=tau.copy(), n_type1_devices=n_t1, n_type2_devices=alpha.shape[1] - n_t1,
        n_type1_uavs=u_t1, n_type2_uavs=beta.shape[1] - u_t1, audit_error=audit,
        beta=beta, uav_xy=plan.uav_xy)

    device_xy, heading = move_devices(state.device_xy, state.device_heading, cfg, rngs)
    nxt = WorldState(slot=state.slot + 1, device_xy=device_xy, device_heading=heading,
                     device_energy=energy, ap_gain=ap_gain(device_xy, state.ap_xyz, cfg),
                     uav_xy=plan.uav_xy, uav_energy=uav_after, uav_beta=beta,
                     ap_xyz=state.ap_xyz)
    return nxt, record


# --------------------------------------------------------------------------------------------
# Manhattan mobility (model.md section 1)
# --------------------------------------------------------------------------------------------

def _draws(rngs, m):
    """One (2, M) block of uniforms per environment: speed and turn."""
    return np.stack([r.random((2, m)) for r in rngs], axis=0)


def move_devices(xy, heading, cfg: WpmecConfig, rngs):
    """Advance every device along its street; turn at an intersection; stay on the grid.

    At most one intersection is crossed per slot (config requires speed_max * T < spacing). At an
    intersection: straight p, left (1-p)/2, right (1-p)/2, among the headings that stay inside
    the area (renormalised); along the border when straight leads out; back only if nothing else.
    """
    world, dev = cfg.world, cfg.device
    sp, side = world.street_spacing, world.area_side
    u = _draws(rngs, xy.shape[1])
    dist = (dev.speed_min + (dev.speed_max - dev.speed_min) * u[:, 0]) * world.slot_length
    along_x = (heading % 2) == 0
    sign = np.where(heading < 2, 1.0, -1.0)
    s = np.where(along_x, xy[..., 0], xy[..., 1])
    cross = np.where(along_x, xy[..., 1], xy[..., 0])
    k = s / sp
    nxt = np.where(sign > 0, (np.floor(k + 1e-9) + 1.0) * sp, (np.ceil(k - 1e-9) - 1.0) * sp)
    to_int = np.abs(nxt - s)
    passes = dist >= to_int
    s_new = np.where(passes, nxt, s + sign * dist)
    remaining = np.where(passes, dist - to_int, 0.0)

    # Intersection point and the allowed headings there.
    ix = np.where(along_x, s_new, cross)
    iy = np.where(along_x, cross, s_new)
    eps = 1e-9
    allowed = np.stack([ix < side - eps, iy < side - eps, ix > eps, iy > eps], axis=-1)
    left, right = (heading + 1) % 4, (heading + 3) % 4
    cand = np.stack([heading, left, right], axis=-1)
    ok = np.take_along_axis(allowed, cand.astype(np.int64), axis=-1)
    ps = dev.p_straight
    w = ok * np.array([ps, (1 - ps) / 2, (1 - ps) / 2])
    none = w.sum(axis=-1) == 0
    w = np.where(none[..., None], ok * np.array([0.0, 1.0, 1.0]), w)
    total = w.sum(axis=-1)
    cum = np.cumsum(w, axis=-1) / np.where(total > 0, total, 1.0)[..., None]
    pick = (u[:, 1][..., None] >= cum[..., :2]).sum(axis=-1)
    turned = np.take_along_axis(cand, pick[..., None].astype(np.int64), axis=-1)[..., 0]
    turned = np.where(total > 0, turned, (heading + 2) % 4)
    new_heading = np.where(passes, turned, heading).astype(np.int8)

    # After an intersection, move the remaining distance along the new heading.
    x = np.where(passes, ix + _HEADING_X[new_heading] * remaining,
                 np.where(along_x, s_new, cross))
    y = np.where(passes, iy + _HEADING_Y[new_heading] * remaining,
                 np.where(along_x, cross, s_new))
    out = np.stack([np.clip(x, 0.0, side), np.clip(y, 0.0, side)], axis=-1)
    return out, new_heading


# --------------------------------------------------------------------------------------------
# Initial state (model.md section 1)
# --------------------------------------------------------------------------------------------

def initial_state(cfg: WpmecConfig, seeds: list[int]) -> tuple[WorldState, list]:
    """Draw the scenario of every seed; return the state and one Generator per environment."""
    w = cfg.world
    m, n_u, n_ap = w.num_devices, w.num_uavs, w.num_aps
    n_streets = int(round(w.area_side / w.street_spacing)) + 1
    rngs = [np.random.default_rng(int(s)) for s in seeds]
    ap, dxy, head, de, uxy, ue = [], [], [], [], [], []
    for r in rngs:
        ap_xy = r.random((n_ap, 2)) * w.area_side
        ap.append(np.concatenate([ap_xy, np.full((n_ap, 1), w.ap_height)], axis=1))
        horizontal = r.random(m) < 0.5
        street = r.integers(0, n_streets, m) * w.street_spacing
        along = r.random(m) * w.area_side
        dxy.append(np.stack([np.where(horizontal, along, street),
                             np.where(horizontal, street, along)], axis=1))
        forward = r.random(m) < 0.5
        h = np.where(horizontal, np.where(forward, 0, 2), np.where(forward, 1, 3))
        # A device at the very end of its street faces inward.
        h = np.where((along >= w.area_side) & (h < 2), h + 2, h)
        h = np.where((along <= 0) & (h >= 2), h - 2, h)
        head.append(h.astype(np.int8))
        de.append(r.random(m) * cfg.device.battery_capacity)
        uxy.append(r.random((n_u, 2)) * w.area_side)
        lo, hi = cfg.uav.initial_energy_min, cfg.uav.initial_energy_max
        ue.append((lo + (hi - lo) * r.random(n_u)) * cfg.uav.battery_capacity)
    device_xy = np.stack(dxy)
    ap_xyz = np.stack(ap)
    state = WorldState(slot=0, device_xy=device_xy, device_heading=np.stack(head),
                       device_energy=np.stack(de), ap_gain=ap_gain(device_xy, ap_xyz, cfg),
                       uav_xy=np.stack(uxy), uav_energy=np.stack(ue),
                       uav_beta=np.ones((len(seeds), n_u), dtype=np.int8), ap_xyz=ap_xyz)
    return state, rngs


def threshold_alpha(energy, cfg: WpmecConfig, local: bool = True):
    """alpha* = 1 iff E > Theta_s = (k f^3 + P) T (13) — also the simulator's fallback."""
    dev = cfg.device
    p_loc = dev.energy_coefficient * dev.cpu_frequency ** 3 if local else 0.0
    return (energy > (p_loc + dev.tx_power) * cfg.world.slot_length).astype(np.int8)
