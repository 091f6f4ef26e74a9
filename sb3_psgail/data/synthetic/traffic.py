"""The synthetic highway's microsimulation: IDM car following, MOBIL lane changes, minimum-jerk lateral motion, a ramp.

The models are described in :mod:`sb3_psgail.data.synthetic`; the IDM and MOBIL maths are
:mod:`sb3_psgail.agents.idm`, shared with the IDM baseline driver.
"""

from __future__ import annotations

import math

import numpy as np

from sb3_psgail.agents.idm import idm_acceleration, mobil_incentive, mobil_is_safe
from sb3_psgail.data.ngsim.constants import CLASS_CAR, CLASS_TRUCK
from sb3_psgail.data.synthetic.config import FRAME_DT, SyntheticConfig

#: Peak of the second derivative of the minimum-jerk profile 10τ³ − 15τ⁴ + 6τ⁵ (reached at τ = 1/2 ± √3/6).
_QUINTIC_PEAK_CURVATURE = 10.0 / math.sqrt(3.0)
#: Below this speed a vehicle does not start a discretionary lane change. Units: m/s
_MIN_LANE_CHANGE_SPEED = 1.0


# ----------------------------------------------------------------------------------------------------------------------
# simulation

#: Per-vehicle state: name -> dtype. Rows are vehicles currently on the simulated road, in no particular order.
_STATE = {
    "vid": np.int64,
    "cls": np.int64,
    "length": np.float64,  # Units: m
    "width": np.float64,  # Units: m
    "v0": np.float64,  # Units: m/s
    "T": np.float64,  # Units: s
    "a": np.float64,  # Units: m/s²
    "b": np.float64,  # Units: m/s²
    "s0": np.float64,  # Units: m
    "delta": np.float64,
    "p": np.float64,
    "lc_time": np.float64,  # Units: s
    "s": np.float64,  # front bumper along the road. Units: m
    "v": np.float64,  # longitudinal speed. Units: m/s
    "d": np.float64,  # front-centre lateral position from the left road edge, growing right. Units: m
    "vd": np.float64,  # lateral speed, growing right. Units: m/s
    "lane": np.int64,  # lane driven in, or changed into (0 = leftmost)
    "src": np.int64,  # lane being left during a lane change, -1 otherwise
    "tau": np.float64,  # lane-change progress in [0, 1]
    "cooldown": np.float64,  # Units: s
    "speed_prev": np.float64,  # speed at the previous frame. Units: m/s
    "t_scale": np.float64,  # fraction of T currently accepted (headway relaxation after a merge)
}
#: State field -> DriverDistribution field it is drawn from.
_DRIVER_FIELDS = dict(
    v0="desired_speed", T="time_headway", a="max_accel", b="comfortable_decel", s0="min_gap", delta="accel_exponent",
    p="politeness", lc_time="lane_change_duration", length="length", width="width",
)  # fmt: skip


def _quintic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk profile p(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its derivative, for τ in [0, 1]."""
    t2 = tau * tau
    return t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2), 30.0 * t2 * (1.0 - 2.0 * tau + t2)


class _Traffic:
    """The simulation state and its step; internal to :func:`simulate_traffic`."""

    def __init__(self, config: SyntheticConfig) -> None:
        c = self.c = config
        sim_seq, noise_seq = np.random.SeedSequence(c.seed).spawn(2)
        self.rng = np.random.default_rng(sim_seq)
        self.noise_rng = np.random.default_rng(noise_seq)
        self.ramp = c.n_lanes if c.on_ramp else -1
        self.s_min = -c.upstream_buffer  # Units: m
        self.s_max = c.road_length + c.downstream_buffer  # Units: m
        self.stop_line = c.ramp_end - c.ramp_stop_margin  # Units: m
        self.dt = FRAME_DT / c.substeps  # Units: s
        # lane-change progress rate bound: peak lateral accel W p''max rate² over v is the turn rate. Units: m·s/rad
        self.turn_k = _QUINTIC_PEAK_CURVATURE * c.lane_width / c.max_lane_change_turn_rate
        # heading bound: peak lateral speed 1.875 W rate over v is tan(heading). Units: 1/m
        self.heading_k = math.tan(c.max_lane_change_heading) / (1.875 * c.lane_width)
        self.delta4 = {float(d.accel_exponent.low) for d in (c.car, c.truck)} == {4.0} and all(
            d.accel_exponent.high == 4.0 for d in (c.car, c.truck)
        )
        self.key_stride = 10.0 * (self.s_max - self.s_min + 1.0)  # lanes are sorted as lane * stride + s
        self.st: dict[str, np.ndarray] = {k: np.zeros(0, dtype=t) for k, t in _STATE.items()}
        self.next_id = 1
        self._make_demand()
        self._place_initial()
        self.rows: list[tuple[np.ndarray, ...]] = []

    # -- drivers --------------------------------------------------------------------------------------------------
    def _draw(self, n: int) -> dict[str, np.ndarray]:
        """Draw ``n`` drivers (class, IDM/MOBIL parameters, size), each field (n,)."""
        truck = self.rng.random(n) < self.c.truck_fraction
        car_draw = {k: getattr(self.c.car, f).sample(self.rng, n) for k, f in _DRIVER_FIELDS.items()}
        truck_draw = {k: getattr(self.c.truck, f).sample(self.rng, n) for k, f in _DRIVER_FIELDS.items()}
        out = {k: np.where(truck, truck_draw[k], car_draw[k]) for k in _DRIVER_FIELDS}
        out["cls"] = np.where(truck, CLASS_TRUCK, CLASS_CAR)
        return out

    def _append(self, drivers: dict[str, np.ndarray], s: np.ndarray, v: np.ndarray, lane: np.ndarray) -> None:
        """Add vehicles to the road at front position ``s`` with speed ``v``, centred in ``lane``."""
        n = len(s)
        new = dict(drivers)
        new.update(
            vid=np.arange(self.next_id, self.next_id + n),
            s=s,
            v=v,
            d=(lane + 0.5) * self.c.lane_width,
            vd=np.zeros(n),
            lane=lane,
            src=np.full(n, -1),
            tau=np.zeros(n),
            cooldown=np.zeros(n),
            speed_prev=v,
            t_scale=np.ones(n),
        )
        self.next_id += n
        for k, t in _STATE.items():
            self.st[k] = np.concatenate([self.st[k], np.asarray(new[k], dtype=t)])

    def _make_demand(self) -> None:
        """Arrival times and drivers of every entry lane, drawn up front so that demand does not depend on traffic."""
        c = self.c
        lanes = list(range(c.n_lanes)) + ([self.ramp] if c.on_ramp else [])
        rates = [c.inflow] * c.n_lanes + ([c.ramp_inflow] if c.on_ramp else [])
        t_end = c.duration + FRAME_DT
        times, lane_of = [], []
        for lane, q in zip(lanes, rates, strict=True):  # setup, once per lane
            if q <= 0:
                continue
            n = int((c.warmup + t_end) * q * 1.5) + 10
            t = -c.warmup + np.cumsum(c.min_entry_headway + self.rng.exponential(1.0 / q - c.min_entry_headway, n))
            while t[-1] < t_end:
                more = c.min_entry_headway + self.rng.exponential(1.0 / q - c.min_entry_headway, n)
                t = np.concatenate([t, t[-1] + np.cumsum(more)])
            t = t[t < t_end]
            times.append(t)
            lane_of.append(np.full(len(t), lane))
        n_lanes_total = c.n_total_lanes
        self.q_time = np.concatenate(times) if times else np.zeros(0)
        q_lane = np.concatenate(lane_of) if lane_of else np.zeros(0, dtype=np.int64)
        order = np.lexsort((self.q_time, q_lane))
        self.q_time, q_lane = self.q_time[order], q_lane[order]
        self.q_drivers = self._draw(len(self.q_time))
        self.q_start = np.searchsorted(q_lane, np.arange(n_lanes_total))
        self.q_end = np.searchsorted(q_lane, np.arange(n_lanes_total), side="right")
        self.q_next = self.q_start.copy()

    def _place_initial(self) -> None:
        """Fill the main lanes at the start of the warm-up at a uniform density, each vehicle at a safe gap."""
        c = self.c
        mean_v0 = (1 - c.truck_fraction) * c.car.desired_speed.mean + c.truck_fraction * c.truck.desired_speed.mean
        density = c.initial_density / 1000.0 if c.initial_density is not None else c.inflow / mean_v0  # Units: veh/m
        if density <= 0:
            return
        span = self.s_max - self.s_min
        per_lane = int(span * density) + 1
        n = per_lane * c.n_lanes
        drv = self._draw(n)
        lane = np.repeat(np.arange(c.n_lanes), per_lane)
        v = np.minimum(drv["v0"], 0.9 * mean_v0)
        # front of each vehicle behind the previous one of its lane: at least the leader's length plus the IDM gap
        lead_len = np.roll(drv["length"], 1)
        step = np.maximum(self.rng.uniform(0.7, 1.3, n) / density, lead_len + drv["s0"] + drv["T"] * v)
        step[np.arange(c.n_lanes) * per_lane] = self.rng.uniform(0.0, 1.0 / density, c.n_lanes)
        s = self.s_max - (np.cumsum(step.reshape(c.n_lanes, per_lane), axis=1)).ravel()
        keep = s - drv["length"] >= self.s_min
        self._append({k: a[keep] for k, a in drv.items()}, s[keep], v[keep], lane[keep])

    # -- lanes ----------------------------------------------------------------------------------------------------
    def _occupancy(self) -> tuple[np.ndarray, np.ndarray]:
        """Every (lane, vehicle) pair where the vehicle's body is, sorted by lane then position.

        A changing vehicle is listed in its target lane from the start and in its source lane while its body still
        overlaps it, so followers in both lanes see it.

        :return: ``(lane, vehicle)``, each (num_entries,) int64
        """
        st = self.st
        changing = st["src"] >= 0
        src_centre = (st["src"] + 0.5) * self.c.lane_width
        overlap = changing & (np.abs(st["d"] - src_centre) < 0.5 * (self.c.lane_width + st["width"]))
        veh = np.concatenate([np.arange(len(st["s"])), np.flatnonzero(overlap)])
        lane = np.concatenate([st["lane"], st["src"][overlap]])
        order = np.lexsort((st["s"][veh], lane))
        return lane[order], veh[order]

    def _idm(self, i: np.ndarray, gap: np.ndarray, v_lead: np.ndarray, t_scale: np.ndarray | None = None) -> np.ndarray:
        """IDM acceleration of vehicles ``i`` behind a leader at bumper gap ``gap`` (inf: free road) moving at ``v_lead``.

        ``t_scale`` overrides the vehicles' current headway fraction (used to judge a merge at the relaxed headway).
        """
        st = self.st
        v = st["v"][i]
        return idm_acceleration(
            v, st["v0"][i], gap, v - v_lead, max_accel=st["a"][i], comfortable_decel=st["b"][i],
            time_headway=st["T"][i] * (st["t_scale"][i] if t_scale is None else t_scale), min_gap=st["s0"][i],
            delta=None if self.delta4 else st["delta"][i],  # None: δ = 4 by plain products, the same on every CPU
        )  # fmt: skip

    def _accelerations(self, el: np.ndarray, ev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """IDM accelerations per occupancy entry and per vehicle (the most restrictive of its lanes).

        :return: ``(acc_entry, acc)``: (num_entries,) and (num_vehicles,). Units: m/s²
        """
        st = self.st
        lead = np.full(len(ev), -1)
        same = el[1:] == el[:-1]
        lead[:-1] = np.where(same, ev[1:], -1)
        has = lead >= 0
        li = np.where(has, lead, 0)
        gap = np.where(has, st["s"][li] - st["length"][li] - st["s"][ev], np.inf)
        acc_e = self._idm(ev, gap, np.where(has, st["v"][li], st["v"][ev]))
        if self.ramp >= 0:
            # ramp vehicles that have not started merging brake for the stop line before the end of the ramp
            waiting = (el == self.ramp) & (st["lane"][ev] == self.ramp)
            if waiting.any():
                w = np.flatnonzero(waiting)
                acc_e[w] = np.minimum(acc_e[w], self._idm(ev[w], self.stop_line - st["s"][ev[w]], np.zeros(len(w))))
            if self.c.merge_courtesy:
                self._merge_cooperation(el, ev, acc_e)
        acc = np.full(len(st["s"]), np.inf)
        np.minimum.at(acc, ev, acc_e)
        return acc_e, np.maximum(acc, -self.c.max_decel)

    def _merge_cooperation(self, el: np.ndarray, ev: np.ndarray, acc_e: np.ndarray) -> None:
        """Ramp vehicles in the merge zone and the lane beside them adapt to each other (updates ``acc_e`` in place).

        Each vehicle beside the ramp also follows the next waiting ramp vehicle ahead (courtesy), and each waiting
        ramp vehicle also follows the next vehicle ahead beside it (matching the target lane's speed), both only
        when it costs no more than the driver's comfortable deceleration. Without this a ramp vehicle would reach the
        stop line faster or slower than the main lane and, in dense traffic, wait there for a gap of about 100 m.
        """
        st = self.st
        waiting = np.flatnonzero((el == self.ramp) & (st["lane"][ev] == self.ramp) & (st["s"][ev] >= self.c.ramp_start))
        beside = np.flatnonzero(el == self.ramp - 1)
        if waiting.size == 0 or beside.size == 0:
            return
        for followers, leaders in ((beside, waiting), (waiting, beside)):  # the two directions
            lead_veh = ev[leaders]  # sorted by position, as the entries are
            k = np.searchsorted(st["s"][lead_veh], st["s"][ev[followers]], side="right")
            has = k < len(lead_veh)
            e, ahead = followers[has], lead_veh[k[has]]
            me = ev[e]
            a_c = self._idm(me, st["s"][ahead] - st["length"][ahead] - st["s"][me], st["v"][ahead])
            ok = a_c >= -st["b"][me]
            acc_e[e[ok]] = np.minimum(acc_e[e[ok]], a_c[ok])

    def _lane_changes(self, el: np.ndarray, ev: np.ndarray, acc_e: np.ndarray, acc: np.ndarray, side: int) -> None:
        """MOBIL: start the lane changes towards ``side`` (-1 left, +1 right) that are safe and worth it.

        One side per step, alternating, so two vehicles never move into the same gap from opposite sides at once.
        """
        c, st = self.c, self.st
        n = len(st["s"])
        s, v, lane = st["s"], st["v"], st["lane"]
        target = lane + side
        free = (st["src"] < 0) & (st["cooldown"] <= 0)
        cand = free & (lane != self.ramp) & (target >= 0) & (target < c.n_lanes) & (v >= _MIN_LANE_CHANGE_SPEED)
        mandatory = np.zeros(n, dtype=bool)
        if self.ramp >= 0 and side < 0:
            # a ramp vehicle may start merging only if its centre will have crossed into the main lane by ramp_end
            v_eff = np.maximum(v, 4.0)
            reach = 1.3 * 0.5 * np.maximum(v_eff * st["lc_time"], np.sqrt(v_eff * self.turn_k)) + 5.0
            mandatory = free & (lane == self.ramp) & (s >= c.ramp_start) & (s + reach <= c.ramp_end)
        i = np.flatnonzero(cand | mandatory)
        if i.size == 0:
            return
        num = len(el)
        key = el * self.key_stride + s[ev]
        tl = target[i]
        # neighbours in the target lane: first entry ahead (new leader) and the one behind it (new follower)
        k = np.searchsorted(key, tl * self.key_stride + s[i])
        k_cl = np.minimum(k, num - 1)
        has_nl = (k < num) & (el[k_cl] == tl)
        nl = np.where(has_nl, ev[k_cl], 0)
        f_cl = np.maximum(k - 1, 0)
        has_nf = (k > 0) & (el[f_cl] == tl)
        nf = np.where(has_nf, ev[f_cl], 0)
        gap_front = np.where(has_nl, s[nl] - st["length"][nl] - s[i], np.inf)
        gap_back = np.where(has_nf, s[i] - st["length"][i] - s[nf], np.inf)
        # merges are judged at the relaxed headway their drivers accept; discretionary changes at the current one
        mand_i = mandatory[i]
        relaxed = c.merge_headway_factor
        a_c_new = self._idm(i, gap_front, np.where(has_nl, v[nl], v[i]), np.where(mand_i, relaxed, st["t_scale"][i]))
        a_n_new = self._idm(nf, gap_back, v[i], np.where(mand_i, np.minimum(relaxed, st["t_scale"][nf]), st["t_scale"][nf]))
        # the old follower and old leader, around the candidate's own entry in its lane
        own = el == lane[ev]
        pos = np.zeros(n, dtype=np.int64)
        pos[ev[own]] = np.flatnonzero(own)
        p = pos[i]
        o_cl = np.maximum(p - 1, 0)
        has_o = (p > 0) & (el[o_cl] == lane[i])
        ov = ev[o_cl]
        l_cl = np.minimum(p + 1, num - 1)
        has_ol = (p + 1 < num) & (el[l_cl] == lane[i])
        ol = ev[l_cl]
        gap_o = np.where(has_ol, s[ol] - st["length"][ol] - s[ov], np.inf)
        a_o_new = self._idm(ov, gap_o, np.where(has_ol, v[ol], v[ov]))
        gain_n = np.where(has_nf, a_n_new - acc_e[f_cl], 0.0)
        gain_o = np.where(has_o, a_o_new - acc_e[o_cl], 0.0)
        incentive = mobil_incentive(a_c_new, acc[i], gain_n, gain_o, st["p"][i])
        safe = (
            (gap_front >= c.min_lane_change_gap)
            & (gap_back >= c.min_lane_change_gap)
            & mobil_is_safe(a_c_new, c.safe_decel)
            & (~has_nf | mobil_is_safe(a_n_new, c.safe_decel))
        )
        ok = safe & (mand_i | (incentive > c.lane_change_threshold))
        go = i[ok]
        st["src"][go] = lane[go]
        st["lane"][go] = target[go]
        st["tau"][go] = 0.0
        merged = ok & mand_i
        st["t_scale"][i[merged]] = relaxed
        nf_m = nf[merged & has_nf]
        st["t_scale"][nf_m] = np.minimum(st["t_scale"][nf_m], relaxed)

    # -- time -----------------------------------------------------------------------------------------------------
    def _insert(self, el: np.ndarray, ev: np.ndarray, t: float) -> None:
        """Let the next queued vehicle of each entry lane in at the upstream end when its gap allows it."""
        st = self.st
        if len(self.q_time) == 0:
            return
        lanes = np.flatnonzero((self.q_next < self.q_end) & (self.q_time[np.minimum(self.q_next, len(self.q_time) - 1)] <= t))
        if lanes.size == 0:
            return
        q = self.q_next[lanes]
        drv = {k: a[q] for k, a in self.q_drivers.items()}
        # last vehicle of each lane: the first occupancy entry of that lane
        gap = np.full(len(lanes), np.inf)  # Units: m
        v_last = np.full(len(lanes), np.inf)  # Units: m/s
        if len(el):
            first = np.minimum(np.searchsorted(el, lanes), len(el) - 1)
            has = el[first] == lanes
            last = ev[first[has]]
            gap[has] = st["s"][last] - st["length"][last] - self.s_min
            v_last[has] = st["v"][last]
        # enter at the equilibrium gap for following the last vehicle at its speed, and no faster than 1 m/s above it
        ok = gap >= drv["s0"] + drv["T"] * np.minimum(v_last, drv["v0"])
        v_in = np.minimum(drv["v0"], np.minimum(v_last + 1.0, (gap - drv["s0"]) / drv["T"]))
        if not ok.any():
            return
        self.q_next[lanes[ok]] += 1
        self._append({k: a[ok] for k, a in drv.items()}, np.full(int(ok.sum()), self.s_min), v_in[ok], lanes[ok])

    def step(self, t: float, parity: int) -> None:
        """Advance the traffic by one simulation step ``self.dt`` from time ``t``."""
        c, st, dt = self.c, self.st, self.dt
        self._insert(*self._occupancy(), t)
        el, ev = self._occupancy()
        acc_e, acc = self._accelerations(el, ev)
        self._lane_changes(el, ev, acc_e, acc, -1 if parity % 2 == 0 else 1)
        # longitudinal: ballistic update that stops at v = 0 instead of reversing
        v = st["v"]
        v_new = v + acc * dt
        stops = v_new < 0
        ds = np.where(stops, -0.5 * v * v / np.where(stops, acc, -1.0), v * dt + 0.5 * acc * dt * dt)
        st["s"] = st["s"] + ds
        st["v"] = np.maximum(v_new, 0.0)
        # lateral: minimum-jerk progress, slowed at low speed to bound the turn rate
        ch = np.flatnonzero(st["src"] >= 0)
        if ch.size:
            tau = np.minimum(st["tau"][ch] + self._lc_rate(ch, v[ch]) * dt, 1.0)
            rate = self._lc_rate(ch, st["v"][ch])
            prof, dprof = _quintic(tau)
            span = (st["lane"][ch] - st["src"][ch]) * c.lane_width
            st["tau"][ch] = tau
            st["d"][ch] = (st["src"][ch] + 0.5) * c.lane_width + span * prof
            st["vd"][ch] = span * dprof * rate
            done = ch[tau >= 1.0]
            st["src"][done] = -1
            st["d"][done] = (st["lane"][done] + 0.5) * c.lane_width
            st["vd"][done] = 0.0
            st["cooldown"][done] = c.lane_change_cooldown
        st["cooldown"] = st["cooldown"] - dt
        st["t_scale"] = np.minimum(1.0, st["t_scale"] + dt * (1.0 - c.merge_headway_factor) / c.relaxation_time)
        gone = st["s"] - st["length"] > self.s_max
        if gone.any():
            for k in st:
                st[k] = st[k][~gone]

    def _lc_rate(self, i: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Lane-change progress rate dτ/dt of vehicles ``i`` at speed ``v``: 1 / duration, bounded at low speed by the
        turn rate and heading limits. Units: 1/s"""
        return np.minimum(1.0 / self.st["lc_time"][i], np.minimum(np.sqrt(v / self.turn_k), v * self.heading_k))

    def record(self, frame: int | None) -> None:
        """Update each vehicle's frame-to-frame acceleration and, if ``frame`` is given, store the recorded rows."""
        st = self.st
        speed = np.sqrt(st["v"] ** 2 + st["vd"] ** 2)  # Units: m/s
        acc = (speed - st["speed_prev"]) / FRAME_DT  # one-step backward difference, as in NGSIM. Units: m/s²
        st["speed_prev"] = speed
        if frame is None:
            return
        m = (st["s"] >= 0.0) & (st["s"] <= self.c.road_length)
        lane_id = np.clip(np.floor(st["d"][m] / self.c.lane_width).astype(np.int64), 0, self.c.n_total_lanes - 1) + 1
        self.rows.append(
            (st["vid"][m], np.full(int(m.sum()), frame), st["s"][m], st["d"][m], speed[m], acc[m], lane_id,
             st["length"][m], st["width"][m], st["cls"][m])
        )  # fmt: skip


def run_traffic(config: SyntheticConfig) -> _Traffic:
    """Simulate the warm-up and the recorded time; the recorded rows are in the returned state's ``rows``.

    :param config: the settings
    :return: the simulation after its last step
    """
    sim = _Traffic(config)
    n_warm = round(config.warmup / FRAME_DT)
    n_rec = round(config.duration / FRAME_DT)
    for f in range(n_warm + n_rec):
        sim.record(config.first_frame + f - n_warm if f >= n_warm else None)
        for sub in range(config.substeps):
            k = f * config.substeps + sub
            sim.step(-config.warmup + k * sim.dt, k)
    return sim
