"""A plain reference of one WPMEC slot, written from ``shared/docs/model.md`` sections 1-5.

One environment, scalar Python floats, a loop over the devices and one over the UAVs, the
formulas as the specification writes them: no batching, no packed blocks, no caches. It is slow
and meant to be read; ``tests/property/test_physics_reference.py`` checks that the packed fast
core (``wpmec_sim.physics``) computes the same slot.

Device mobility (the random walk of step 6) is not here: it is checked by its own invariants in
``tests/property/test_physics_properties.py``.

Readings of the specification that the formulas alone leave open (each one also what
``physics.py`` does; see the test's module docstring for how they were settled):

* Clamping (section 5, step 3): the waypoint is clamped to the area first, then the displacement
  to ``max_speed * T``. The airspeed is the distance actually flown over T, at least v*.
* A device with no type-1 UAV "cannot offload" (section 2): in its offloading phase it neither
  transmits (no P_m spent, no bits) nor harvests (its harvest share is still ``1 - o_m``).
* Forced charging (section 5, "a UAV that cannot pay ... is forced to charge"): a UAV asked to
  serve whose battery cannot pay the type-1 energy of (8), ``T (P_f + k_u f_u^3)``, i.e. whose
  constraint (10c) fails with no harvest (a serving UAV harvests nothing), charges instead, and
  that is the counted violation. A charging UAV pays its flight from battery + laser harvest; what
  it still cannot pay is recorded as unpaid (not consumed), not as a violation.
* Batteries are clipped at the end of each device phase and at the end of the slot for a UAV;
  the excess is wasted.
"""
from __future__ import annotations

import math


def _clip(v: float, lo: float, hi: float) -> float:
    return min(max(v, lo), hi)


# --------------------------------------------------------------------------------------------
# Section 2: channels
# --------------------------------------------------------------------------------------------

def device_uav_gain(cfg, device_xy, uav_xy) -> float:
    """(2) h_mu = xi0 / (H^2 + ||q_u - q_m||^2), the device at z = 0, the UAV at altitude H."""
    dx = uav_xy[0] - device_xy[0]
    dy = uav_xy[1] - device_xy[1]
    horizontal2 = dx * dx + dy * dy
    return cfg.channel.reference_gain / (horizontal2 + cfg.world.uav_altitude ** 2)


def uplink_rate(cfg, gain: float) -> float:
    """R_m = B log2(1 + P_m h_mu / delta2)."""
    ch = cfg.channel
    return ch.bandwidth * math.log2(1.0 + cfg.device.tx_power * gain / ch.noise_power)


def ap_gain(cfg, device_xy, ap_xyz) -> float:
    """(3) hhat_m = sum over the APs of g0 d_mn^-kappa, d_mn the 3-D distance (device at z = 0)."""
    total = 0.0
    for ax, ay, az in ap_xyz:
        d = math.sqrt((device_xy[0] - ax) ** 2 + (device_xy[1] - ay) ** 2 + az ** 2)
        total += cfg.channel.ap_gain * d ** (-cfg.channel.ap_path_loss_exponent)
    return total


def laser_gain(cfg, uav_xy) -> float:
    """(6) g_ua = G theta exp(-phi d) / (F + nu d)^2, d the 3-D distance to the emitter."""
    ch = cfg.channel
    lx, ly, lz = cfg.world.laser_position
    d = math.sqrt((uav_xy[0] - lx) ** 2 + (uav_xy[1] - ly) ** 2
                  + (cfg.world.uav_altitude - lz) ** 2)
    return (ch.laser_aperture * ch.laser_optical_efficiency * math.exp(-ch.laser_attenuation * d)
            / (ch.laser_beam_size + ch.laser_divergence * d) ** 2)


def links(cfg, device_xy, uav_xy, beta):
    """Each device's target (Sec. III-C): the type-1 UAV with the best channel, the first of
    equals; (target or -1, rate, gain) per device. Without a type-1 UAV: no target, R_m = 0."""
    out = []
    for q_m in device_xy:
        best, best_gain = -1, 0.0
        for u, q_u in enumerate(uav_xy):
            if beta[u] == 1:
                g = device_uav_gain(cfg, q_m, q_u)
                if best < 0 or g > best_gain:
                    best, best_gain = u, g
        out.append((best, uplink_rate(cfg, best_gain) if best >= 0 else 0.0, best_gain))
    return out


# --------------------------------------------------------------------------------------------
# Section 4: UAV flight
# --------------------------------------------------------------------------------------------

def loiter_speed(cfg) -> float:
    """v* = (zeta2 / (3 zeta1))^(1/4), the speed of least flight power."""
    return (cfg.uav.zeta2 / (3.0 * cfg.uav.zeta1)) ** 0.25


def flight_power(cfg, v: float) -> float:
    """(7) P_f(v) = zeta1 v^3 + zeta2 / v."""
    return cfg.uav.zeta1 * v ** 3 + cfg.uav.zeta2 / v


def fly(cfg, position, waypoint):
    """Section 5 step 3: clamp the waypoint to the area, then the step to max_speed * T; the
    airspeed is max(distance flown / T, v*) (a fixed wing cannot hover)."""
    side, T = cfg.world.area_side, cfg.world.slot_length
    wx, wy = _clip(waypoint[0], 0.0, side), _clip(waypoint[1], 0.0, side)
    dx, dy = wx - position[0], wy - position[1]
    dist = math.hypot(dx, dy)
    reach = cfg.uav.max_speed * T
    if dist > reach:
        new = (position[0] + dx * reach / dist, position[1] + dy * reach / dist)
    else:
        new = (wx, wy)
    flown = math.hypot(new[0] - position[0], new[1] - position[1])
    return new, max(flown / T, loiter_speed(cfg))


# --------------------------------------------------------------------------------------------
# Section 5: one slot
# --------------------------------------------------------------------------------------------

def plan(cfg, device_xy, uav_xy, beta, waypoint):
    """Steps 3 and the channels of step 4 for the requested beta: what the device side sees."""
    flights = [fly(cfg, q, w) for q, w in zip(uav_xy, waypoint)]
    new_xy = [f[0] for f in flights]
    speed = [f[1] for f in flights]
    p_fly = [flight_power(cfg, v) for v in speed]
    p_cpu = cfg.uav.energy_coefficient * cfg.uav.cpu_frequency ** 3
    uav_power = sum(p + b * p_cpu for p, b in zip(p_fly, beta))
    lk = links(cfg, device_xy, new_xy, beta)
    return {"uav_xy": new_xy, "airspeed": speed, "flight_power": p_fly, "uav_power": uav_power,
            "target": [t for t, _, _ in lk], "rate": [r for _, r, _ in lk],
            "gain": [g for _, _, g in lk],
            "tx_power": [cfg.device.tx_power if t >= 0 else 0.0 for t, _, _ in lk]}


def slot(cfg, *, device_xy, device_energy, ap_xyz, uav_xy, uav_energy, beta, waypoint, alpha,
         tau, local=True):
    """One slot of one environment (steps 3-5; the devices do not move). Returns a dict of the
    plan (``"plan"``), the per-device and per-UAV books and the slot totals."""
    w, dev, uav = cfg.world, cfg.device, cfg.uav
    T = w.slot_length
    p = plan(cfg, device_xy, uav_xy, beta, waypoint)

    # UAVs (section 4). Forced charging first: it changes which UAVs serve the devices.
    p_cpu = uav.energy_coefficient * uav.cpu_frequency ** 3
    uavs = []
    for u in range(len(uav_xy)):
        e0, p_f = uav_energy[u], p["flight_power"][u]
        violation = beta[u] == 1 and e0 < T * (p_f + p_cpu)     # (10c) with no harvest
        b = 0 if violation else int(beta[u])
        demand = T * p_f + b * T * p_cpu                        # (8)
        harvest = (1 - b) * uav.laser_efficiency * laser_gain(cfg, p["uav_xy"][u]) \
            * cfg.channel.laser_power * T                       # (6)
        available = e0 + harvest
        paid = min(demand, available)
        after = available - paid
        wasted = max(0.0, after - uav.battery_capacity)
        uavs.append({"violation": violation, "beta": b, "consumed": paid, "harvested": harvest,
                     "unpaid": demand - paid, "wasted": wasted, "before": e0,
                     "after": after - wasted})
    effective_beta = [x["beta"] for x in uavs]
    lk = links(cfg, device_xy, p["uav_xy"], effective_beta)

    # Devices (section 3), phase by phase with energy causality.
    p_local = dev.energy_coefficient * dev.cpu_frequency ** 3 if local else 0.0
    local_rate = dev.cpu_frequency / dev.cycles_per_bit if local else 0.0
    harvest_power = [dev.harvest_efficiency * ap_gain(cfg, q, ap_xyz) * cfg.channel.ap_power
                     for q in device_xy]
    devices = []
    for m in range(len(device_xy)):
        target, rate, _ = lk[m]
        energy = device_energy[m]
        books = {"bits_local": 0.0, "bits_offloaded": 0.0, "consumed": 0.0, "harvested": 0.0,
                 "wasted": 0.0, "before": energy, "deficit": 0.0}
        for phase, duration in ((1, tau * T), (2, (1.0 - tau) * T)):
            offloads = (alpha[m] == 1) == (phase == 1)   # type-1 offloads in phase 1
            harvest = 0.0 if offloads else harvest_power[m] * duration
            transmit = dev.tx_power if offloads and target >= 0 else 0.0
            demand = (p_local + transmit) * duration
            available = energy + harvest
            fraction = available / demand if demand > available else 1.0
            used = min(demand, available)
            books["bits_local"] += fraction * local_rate * duration
            books["bits_offloaded"] += fraction * rate * duration if offloads else 0.0
            books["deficit"] = max(books["deficit"], demand - available)
            after = available - used
            wasted = max(0.0, after - dev.battery_capacity)
            energy = after - wasted
            books["consumed"] += used
            books["harvested"] += harvest
            books["wasted"] += wasted
        books["after"] = energy
        devices.append(books)

    # Totals, efficiency (9) and the energy audit.
    def total(rows, key):
        return sum(r[key] for r in rows)
    bits_local, bits_off = total(devices, "bits_local"), total(devices, "bits_offloaded")
    e_dev, e_uav = total(devices, "consumed"), total(uavs, "consumed")
    h_dev, h_uav = total(devices, "harvested"), total(uavs, "harvested")
    w_dev, w_uav = total(devices, "wasted"), total(uavs, "wasted")
    energy = e_dev + e_uav
    lhs = total(devices, "before") + total(uavs, "before") + h_dev + h_uav
    rhs = total(devices, "after") + total(uavs, "after") + energy + w_dev + w_uav
    return {
        "plan": p, "harvest_power": harvest_power, "ap_gain": [
            ap_gain(cfg, q, ap_xyz) for q in device_xy],
        "effective_target": [t for t, _, _ in lk], "effective_rate": [r for _, r, _ in lk],
        "devices": devices, "uavs": uavs,
        "bits_local": bits_local, "bits_offloaded": bits_off, "bits": bits_local + bits_off,
        "energy_devices": e_dev, "energy_uavs": e_uav, "energy": energy,
        "efficiency": (bits_local + bits_off) / energy if energy > 0 else 0.0,
        "harvested_devices": h_dev, "harvested_uavs": h_uav,
        "wasted_devices": w_dev, "wasted_uavs": w_uav,
        "uav_violations": sum(1 for x in uavs if x["violation"]),
        "uav_unpaid": total(uavs, "unpaid"),
        "n_type1_devices": sum(1 for a in alpha if a == 1),
        "n_type1_uavs": sum(effective_beta),
        "audit_error": abs(lhs - rhs) / max(abs(lhs), 1e-12),
    }
