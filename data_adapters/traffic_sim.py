"""Vectorised micro-simulation behind the synthetic highD generator: a two-direction, multi-lane
highway with IDM car following, per-driver parameters, acceleration noise and MOBIL lane changes.

Positions `u` [m] are vehicle centres along the driving direction, 0 at the upstream edge of the
recorded segment. Several recordings run as one batch: every step works on numpy arrays of all
their vehicles at once, while each recording draws its random numbers from its own generator.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import polars as pl

if TYPE_CHECKING:
    from data_adapters.synthetic import SyntheticConfig

_SPAN = 10_000.0  # [m] key spacing between lanes in the sorted position keys (> simulated road)
_OFFSET = 1_000.0  # [m] keeps every position key positive
_MAX_DECEL = 9.0  # [m/s^2] physical braking limit
_MAX_ACCEL = 4.0  # [m/s^2] physical acceleration limit


@dataclass
class _Fleet:
    """Vehicles as equal-length arrays: identity, driver parameters and state."""

    vid: np.ndarray  # simulation id
    road: np.ndarray  # 2 * recording + (0: drivingDirection 1, upper lanes; 1: direction 2, lower)
    lane: np.ndarray  # lane being driven (0 = rightmost); the target lane while changing
    lane_from: np.ndarray  # lane left while changing, else == lane
    lc_t: np.ndarray  # [s] time since the last lane change started (capped at its duration)
    truck: np.ndarray  # bool
    length: np.ndarray  # [m]
    width: np.ndarray  # [m]
    y_off: np.ndarray  # [m] lateral offset from the lane centre
    v0: np.ndarray  # [m/s] IDM desired speed
    T: np.ndarray  # [s] IDM desired time gap
    amax: np.ndarray  # [m/s^2] IDM maximum acceleration
    b: np.ndarray  # [m/s^2] IDM comfortable deceleration
    s0: np.ndarray  # [m] IDM minimum gap
    u: np.ndarray  # [m] centre position along the driving direction
    v: np.ndarray  # [m/s]
    noise: np.ndarray  # [m/s^2] Ornstein-Uhlenbeck acceleration noise state

    def __len__(self) -> int:
        return len(self.vid)

    def take(self, idx: np.ndarray) -> _Fleet:
        return _Fleet(**{f.name: getattr(self, f.name)[idx] for f in dataclasses.fields(self)})

    def put(self, idx: np.ndarray, other: _Fleet) -> None:
        for f in dataclasses.fields(self):
            getattr(self, f.name)[idx] = getattr(other, f.name)

    def extend(self, other: _Fleet) -> _Fleet:
        return _Fleet(
            **{
                f.name: np.concatenate([getattr(self, f.name), getattr(other, f.name)])
                for f in dataclasses.fields(self)
            }
        )


@dataclass(frozen=True)
class _Lanes:
    """Lane membership sorted by (lane key, position): a changing vehicle is in both its lanes."""

    veh: np.ndarray  # fleet index of each entry
    key: np.ndarray  # road * lanes_per_direction + lane
    sortkey: np.ndarray  # key * _SPAN + u + _OFFSET, ascending
    leader: np.ndarray  # fleet index of the entry's leader in that lane, -1 when none


def _draw(cfg: SyntheticConfig, rng: np.random.Generator, keys: np.ndarray) -> _Fleet:
    """New drivers for the lane keys `keys` of one recording (trucks enter the rightmost lane)."""
    n = len(keys)
    lane = keys % cfg.lanes_per_direction
    p_truck = min(1.0, cfg.truck_share * cfg.lanes_per_direction)
    truck = (lane == 0) & (rng.random(n) < p_truck)
    style = rng.choice(3, size=n, p=np.asarray(cfg.style_shares) / sum(cfg.style_shares))
    gaps = np.array([cfg.time_gap_aggressive, cfg.time_gap_normal, cfg.time_gap_conservative])
    u01 = rng.random((8, n))

    def pick(car: tuple[float, float], trk: tuple[float, float], r: np.ndarray) -> np.ndarray:
        lo = np.where(truck, trk[0], car[0])
        return np.round(lo + r * (np.where(truck, trk[1], car[1]) - lo), 2)

    v0_car = rng.normal(*cfg.desired_speed_car, n)
    v0_truck = rng.normal(*cfg.desired_speed_truck, n)
    return _Fleet(
        vid=np.zeros(n, np.int64),
        road=keys // cfg.lanes_per_direction,
        lane=lane,
        lane_from=lane.copy(),
        lc_t=np.full(n, cfg.lane_change_duration_s),
        truck=truck,
        length=pick(cfg.car_length_m, cfg.truck_length_m, u01[0]),
        width=pick(cfg.car_width_m, cfg.truck_width_m, u01[1]),
        y_off=np.clip(rng.normal(0.0, cfg.lateral_offset_sd_m, n), -0.4, 0.4),
        v0=np.clip(np.where(truck, v0_truck, v0_car), 15.0, 50.0),
        T=gaps[style, 0] + u01[2] * (gaps[style, 1] - gaps[style, 0]),
        amax=pick(cfg.max_accel_car, cfg.max_accel_truck, u01[3]),
        b=cfg.comfort_decel[0] + u01[4] * (cfg.comfort_decel[1] - cfg.comfort_decel[0]),
        s0=cfg.min_gap_m[0] + u01[5] * (cfg.min_gap_m[1] - cfg.min_gap_m[0]),
        u=np.zeros(n),
        v=np.zeros(n),
        noise=np.zeros(n),
    )


def _idm(f: _Fleet, i: np.ndarray, gap: np.ndarray, dv: np.ndarray) -> np.ndarray:
    """IDM acceleration [m/s^2] of vehicles `i` at bumper gap `gap` (inf: free road), approach
    rate dv."""
    v = f.v[i]
    s_star = f.s0[i] + np.maximum(0.0, v * f.T[i] + v * dv / (2.0 * np.sqrt(f.amax[i] * f.b[i])))
    return f.amax[i] * (1.0 - (v / f.v0[i]) ** 4 - (s_star / np.maximum(gap, 0.1)) ** 2)


def _lanes(f: _Fleet, n_lanes: int) -> _Lanes:
    changing = np.flatnonzero(f.lane_from != f.lane)
    veh = np.concatenate([np.arange(len(f)), changing])
    key = np.concatenate(
        [f.road * n_lanes + f.lane, f.road[changing] * n_lanes + f.lane_from[changing]]
    )
    sortkey = key * _SPAN + f.u[veh] + _OFFSET
    order = np.argsort(sortkey, kind="stable")
    veh, key, sortkey = veh[order], key[order], sortkey[order]
    leader = np.full(len(veh), -1)
    same = key[1:] == key[:-1]
    leader[:-1][same] = veh[1:][same]
    return _Lanes(veh=veh, key=key, sortkey=sortkey, leader=leader)


def _gap(f: _Fleet, back: np.ndarray, front: np.ndarray) -> np.ndarray:
    """[m] bumper gap from vehicles `back` to `front` (inf where front is -1)."""
    gap = f.u[front] - f.u[back] - (f.length[front] + f.length[back]) / 2.0
    return np.where(front >= 0, gap, np.inf)


def _accelerations(f: _Fleet, lanes: _Lanes) -> np.ndarray:
    """IDM acceleration of every vehicle: the stricter one over both lanes while changing."""
    lead = lanes.leader
    gap = _gap(f, lanes.veh, lead)
    dv = np.where(lead >= 0, f.v[lanes.veh] - f.v[lead], 0.0)
    acc = np.full(len(f), np.inf)
    np.minimum.at(acc, lanes.veh, _idm(f, lanes.veh, gap, dv))
    return acc


def _neighbours_in(lanes: _Lanes, key: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fleet indices of the vehicle ahead of and behind position `u` in lane `key` (-1: none)."""
    idx = np.searchsorted(lanes.sortkey, key * _SPAN + u + _OFFSET)
    n = len(lanes.veh)
    ahead_ok = (idx < n) & (lanes.key[np.minimum(idx, n - 1)] == key)
    behind_ok = (idx > 0) & (lanes.key[np.maximum(idx - 1, 0)] == key)
    ahead = np.where(ahead_ok, lanes.veh[np.minimum(idx, n - 1)], -1)
    behind = np.where(behind_ok, lanes.veh[np.maximum(idx - 1, 0)], -1)
    return ahead, behind


def _lane_changes(
    cfg: SyntheticConfig, draws: np.ndarray, f: _Fleet, lanes: _Lanes, acc: np.ndarray, dt: float
) -> None:
    """MOBIL (Kesting et al. 2007): some drivers consider a neighbour lane each step and move when
    it is safe and worth it (keep-right bias); the move is instant for followers, lateral over
    time."""
    n_lanes = cfg.lanes_per_direction
    ready = (
        (f.lane_from == f.lane)
        & (f.lc_t >= cfg.lane_change_duration_s)
        & (f.u > 50.0 - cfg.upstream_m)
    )
    c = np.flatnonzero(ready & (draws[0] < cfg.lane_change_rate * dt))
    if len(c) == 0:
        return
    target = f.lane[c] + np.where(draws[1, c] < 0.5, 1, -1)
    ok = (target >= 0) & (target < n_lanes) & ~(f.truck[c] & (target > 1))
    c, target = c[ok], target[ok]
    ahead, behind = _neighbours_in(lanes, f.road[c] * n_lanes + target, f.u[c])
    gap_ahead, gap_behind = _gap(f, c, ahead), _gap(f, behind, c)
    a_self = _idm(f, c, gap_ahead, np.where(ahead >= 0, f.v[c] - f.v[ahead], 0.0))
    b_idx = np.maximum(behind, 0)
    a_behind = np.where(behind >= 0, _idm(f, b_idx, gap_behind, f.v[b_idx] - f.v[c]), 0.0)
    a_behind_now = np.where(behind >= 0, np.minimum(acc[b_idx], f.amax[b_idx]), 0.0)
    gain = a_self - acc[c] + cfg.politeness * (a_behind - a_behind_now)
    needed = np.where(
        target > f.lane[c],
        cfg.lane_change_threshold + cfg.keep_right_bias,
        cfg.lane_change_threshold - cfg.keep_right_bias,
    )
    safe = (
        (gap_ahead > 2.0)
        & (gap_behind > 2.0)
        & (a_self > -cfg.safe_decel)
        & (a_behind > -cfg.safe_decel)
    )
    go = c[safe & (gain > needed)]
    f.lane_from[go] = f.lane[go]
    f.lane[go] = target[safe & (gain > needed)]
    f.lc_t[go] = 0.0


def _move(
    cfg: SyntheticConfig, normal: np.ndarray, f: _Fleet, lanes: _Lanes, acc: np.ndarray, dt: float
) -> np.ndarray:
    """Advance speeds and positions one step (noise, limits, no overlap); return the realised a."""
    phi = np.exp(-dt / cfg.noise_time_s)
    f.noise = phi * f.noise + cfg.accel_noise * np.sqrt(1 - phi**2) * normal
    a = np.clip(acc + f.noise, -_MAX_DECEL, _MAX_ACCEL)
    v_new = np.maximum(f.v + a * dt, 0.0)
    u_new = f.u + 0.5 * (f.v + v_new) * dt
    lead = lanes.leader
    has = lead >= 0
    back, front = lanes.veh[has], lead[has]
    u_max = np.full(len(f), np.inf)
    np.minimum.at(u_max, back, u_new[front] - (f.length[front] + f.length[back]) / 2.0 - 0.5)
    clamp = u_new > u_max
    u_new[clamp] = np.maximum(u_max[clamp], f.u[clamp])
    v_new[clamp] = np.minimum(v_new[clamp], f.v[clamp])
    a_real = (v_new - f.v) / dt
    f.u, f.v = u_new, v_new
    f.lc_t = np.minimum(f.lc_t + dt, cfg.lane_change_duration_s)
    done = f.lc_t >= cfg.lane_change_duration_s
    f.lane_from[done] = f.lane[done]
    return a_real


def _lateral(cfg: SyntheticConfig, f: _Fleet, lane_y: np.ndarray) -> tuple[np.ndarray, ...]:
    """Image y [m] of each centre, dy/dt [m/s] and d2y/dt2 [m/s^2] (cosine lane-change profile)."""
    d = cfg.lane_change_duration_s
    p = np.minimum(f.lc_t / d, 1.0)
    y_from, y_to = lane_y[f.road % 2, f.lane_from], lane_y[f.road % 2, f.lane]
    changing = f.lane_from != f.lane
    dy = np.where(changing, y_to - y_from, 0.0)
    y = np.where(changing, y_from, y_to) + dy * (1 - np.cos(np.pi * p)) / 2 + f.y_off
    vy = dy * np.pi / (2 * d) * np.sin(np.pi * p)
    ay = dy * np.pi**2 / (2 * d**2) * np.cos(np.pi * p)
    return y, vy, ay


def _upstream_ends(f: _Fleet, lanes: _Lanes, n_keys: int) -> tuple[np.ndarray, ...]:
    """Per lane key: whether it holds a vehicle, and the last (upstream-most) one's u, length, v."""
    n = len(lanes.veh)
    if n == 0:
        none = np.zeros(n_keys)
        return np.zeros(n_keys, bool), none + np.inf, none, none
    first = np.minimum(np.searchsorted(lanes.key, np.arange(n_keys)), n - 1)
    has = lanes.key[first] == np.arange(n_keys)
    last = lanes.veh[first]
    return has, np.where(has, f.u[last], np.inf), np.where(has, f.length[last], 0.0), f.v[last]


def _spawn(
    cfg: SyntheticConfig,
    rngs: list[np.random.Generator],
    f: _Fleet,
    lanes: _Lanes,
    pending: _Fleet,
    due: np.ndarray,
) -> tuple[_Fleet, np.ndarray]:
    """Let each due lane's waiting driver in at the upstream end once its desired gap is free (so
    queued arrivals enter as platoons); return the grown fleet and the lanes that took one."""
    u_in = -cfg.upstream_m
    has, u_last, len_last, v_last = _upstream_ends(f, lanes, len(pending))
    gap = u_last - u_in - (len_last + pending.length) / 2
    v_in = np.where(has & (gap < 250.0), np.minimum(pending.v0, v_last), pending.v0)
    enter = np.flatnonzero(due & (gap >= pending.s0 + pending.T * v_in))
    if len(enter) == 0:
        return f, enter
    new = pending.take(enter)
    new.u[:] = u_in
    new.v = v_in[enter]
    for rec, keys in _by_recording(enter, 2 * cfg.lanes_per_direction):
        pending.put(keys, _draw(cfg, rngs[rec], keys))
    return f.extend(new), enter


def _by_recording(keys: np.ndarray, keys_per_recording: int) -> list[tuple[int, np.ndarray]]:
    """(recording, its keys) for each recording that has some of the sorted lane `keys`."""
    rec = keys // keys_per_recording
    starts = np.flatnonzero(np.concatenate([[True], rec[1:] != rec[:-1]]))
    return list(zip(rec[starts].tolist(), np.split(keys, starts[1:]), strict=True))


def _random(rngs: list[np.random.Generator], rec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """This step's random numbers per vehicle, each recording's from its own generator:
    uniforms [2, n] for lane changes and standard normals [n] for the noise."""
    order = np.argsort(rec, kind="stable")
    groups = np.split(order, np.cumsum(np.bincount(rec, minlength=len(rngs)))[:-1])
    uniform, normal = np.empty((2, len(rec))), np.empty(len(rec))
    for rng, idx in zip(rngs, groups, strict=True):
        uniform[:, idx] = rng.random((2, len(idx)))
    for rng, idx in zip(rngs, groups, strict=True):
        normal[idx] = rng.standard_normal(len(idx))
    return uniform, normal


def lane_centres(cfg: SyntheticConfig) -> np.ndarray:
    """[m] image y of each lane centre, [road, lane] (lane 0 = rightmost in its driving
    direction)."""
    upper, lower = lane_markings(cfg)
    j = np.arange(cfg.lanes_per_direction)
    half = cfg.lane_width_m / 2
    return np.stack([upper[j] + half, lower[cfg.lanes_per_direction - 1 - j] + half])


def lane_markings(cfg: SyntheticConfig) -> tuple[np.ndarray, np.ndarray]:
    """[m] image y of the upper and lower lane markings (ascending), as in highD's recordingMeta."""
    upper = cfg.road_top_m + cfg.lane_width_m * np.arange(cfg.lanes_per_direction + 1)
    lower = upper[-1] + cfg.median_m + cfg.lane_width_m * np.arange(cfg.lanes_per_direction + 1)
    return np.round(upper, 2), np.round(lower, 2)


def _record(
    cfg: SyntheticConfig, f: _Fleet, frame: int, a: np.ndarray, lane_y: np.ndarray
) -> tuple[np.ndarray, ...]:
    """State columns of the vehicles whose centre is inside the recorded segment."""
    seen = np.flatnonzero((f.u >= 0.0) & (f.u <= cfg.road_length_m))
    inside = f.take(seen)
    return (
        np.full(len(seen), frame),
        inside.road // 2,
        inside.vid,
        inside.u,
        inside.v,
        a[seen],
        *_lateral(cfg, inside, lane_y),
    )


def _start(cfg: SyntheticConfig, rngs: list[np.random.Generator]) -> tuple[_Fleet, np.ndarray]:
    """The first waiting driver of every lane key and its arrival time [s]."""
    per_rec = 2 * cfg.lanes_per_direction
    pending, arrivals = [], []
    for rec, rng in enumerate(rngs):
        pending.append(_draw(cfg, rng, rec * per_rec + np.arange(per_rec)))
        arrivals.append(rng.exponential(3600.0 / cfg.demand_veh_h_lane, per_rec))
    first = pending[0]
    for more in pending[1:]:
        first = first.extend(more)
    return first, np.concatenate(arrivals)


def simulate(
    cfg: SyntheticConfig, rngs: list[np.random.Generator]
) -> list[tuple[pl.DataFrame, pl.DataFrame]]:
    """Run one recording per generator, as one batch. Returns per recording (states, vehicles):
    states has one row per vehicle per frame while its centre is in the recorded segment (frame
    from 0, vid, u, v, a, y, vy, ay), vehicles one row per vehicle that entered (vid, road 0/1 for
    drivingDirection 1/2, truck, length, width). A recording's result does not depend on the
    others."""
    dt = 1.0 / cfg.frame_rate
    n_lanes = cfg.lanes_per_direction
    lane_y = lane_centres(cfg)
    pending, next_in = _start(cfg, rngs)
    fleet = pending.take(np.arange(0))
    n_warm = round(cfg.warmup_s * cfg.frame_rate)
    states, entered_all, n_entered = [], [], 0
    for step in range(n_warm + round(cfg.duration_s * cfg.frame_rate)):
        lanes = _lanes(fleet, n_lanes)
        acc = _accelerations(fleet, lanes)
        uniform, normal = _random(rngs, fleet.road // 2)
        _lane_changes(cfg, uniform, fleet, lanes, acc, dt)
        a = _move(cfg, normal, fleet, lanes, acc, dt)
        if step >= n_warm:
            states.append(_record(cfg, fleet, step - n_warm, a, lane_y))
        fleet, entered = _spawn(cfg, rngs, fleet, lanes, pending, step * dt >= next_in)
        if (fleet.u > cfg.road_length_m + cfg.downstream_m).any():
            fleet = fleet.take(np.flatnonzero(fleet.u <= cfg.road_length_m + cfg.downstream_m))
        if len(entered):
            new = np.arange(len(fleet) - len(entered), len(fleet))
            fleet.vid[new] = n_entered + np.arange(len(entered))
            n_entered += len(entered)
            entered_all.append(fleet.take(new))
            for rec, keys in _by_recording(entered, 2 * n_lanes):
                next_in[keys] += np.maximum(
                    rngs[rec].exponential(3600.0 / cfg.demand_veh_h_lane, len(keys)), 0.5
                )
    return _split(_states_table(states), _vehicles_table(entered_all), len(rngs))


def _states_table(states: list[tuple[np.ndarray, ...]]) -> pl.DataFrame:
    names = ("frame", "rec", "vid", "u", "v", "a", "y", "vy", "ay")
    cols = [
        np.concatenate([s[i] for s in states]) if states else np.zeros(0) for i in range(len(names))
    ]
    return pl.DataFrame(dict(zip(names, cols, strict=True))).with_columns(
        pl.col("frame", "rec", "vid").cast(pl.Int64)
    )


def _vehicles_table(fleets: list[_Fleet]) -> pl.DataFrame:
    cols = ("vid", "road", "truck", "length", "width")
    data = {c: np.concatenate([getattr(f, c) for f in fleets]) if fleets else [] for c in cols}
    return pl.DataFrame(data).with_columns(
        pl.col("vid").cast(pl.Int64),
        pl.col("road").cast(pl.Int64),
        pl.col("truck").cast(pl.Boolean),
        pl.col("length", "width").cast(pl.Float64),
    )


def _split(
    states: pl.DataFrame, vehicles: pl.DataFrame, n: int
) -> list[tuple[pl.DataFrame, pl.DataFrame]]:
    """Per recording: its states (without rec) and its vehicles (road as 0/1 direction index)."""
    vehicles = vehicles.with_columns(rec=pl.col("road") // 2, road=pl.col("road") % 2)
    return [
        (
            states.filter(pl.col("rec") == k).drop("rec"),
            vehicles.filter(pl.col("rec") == k).drop("rec"),
        )
        for k in range(n)
    ]
