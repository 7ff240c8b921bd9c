"""The closed-form estimator against the algorithm it replaced: same estimates.

`ReferenceEstimator` below is a verbatim copy of autoland/estimation/kalman.py's LandingEstimator
as of commit 6a848da (filterpy's generic KalmanFilter.update for every measurement, every late
fix re-applying the history after it). The tests fly seeded flights through both, measurement
for measurement in arrival order, and compare every estimate, prediction and counter.
"""

from __future__ import annotations

# ---------------------------------------------------------------------------------------------
# Reference: LandingEstimator at 6a848da, unchanged but for its name.
# ---------------------------------------------------------------------------------------------
import bisect
import math
from dataclasses import dataclass, field, replace

import numpy as np
from filterpy.kalman import KalmanFilter

from autoland.control.params import ControlParams
from autoland.estimation.params import EstimatorParams
from autoland.frames import ground_from_body, rot_z, wrap_angle
from autoland.types import MarkerFix, NavSample

_H_NAVDATA = np.hstack([np.zeros((4, 2)), np.eye(4)])  # eq. 4: H = [O_4x2 I_4]


@dataclass(frozen=True)
class Estimate:
    t_s: float
    position_g_m: np.ndarray  # (3,) body origin in G
    velocity_g_m_s: np.ndarray  # (3,)
    yaw_rad: float  # body yaw in G (navdata yaw + vision-learnt offset)
    covariance: np.ndarray  # (6, 6) of [x y z vx vy vz]
    marker_visible: bool  # a fix within marker_timeout_s of t_s
    last_fix_t_s: float | None
    vision_locked: bool  # G known from vision; False: dead reckoning in the assumed G
    frame_resets: int  # snaps to vision so far (the first fix, and re-snaps after drift)
    roll_rad: float = 0.0  # latest navdata attitude (gravity-referenced)
    pitch_rad: float = 0.0

    @property
    def height_m(self) -> float:
        return float(self.position_g_m[2])


@dataclass
class EstimatorCounters:
    navdata: int = 0
    fixes: int = 0
    fixes_fused: int = 0
    rejected_navdata: int = 0  # innovation gate
    rejected_fixes: int = 0  # innovation gate (position)
    rejected_yaw: int = 0  # yaw innovation beyond yaw_gate_rad
    too_late: int = 0  # older than the history: dropped
    replays: int = 0  # late measurements inserted in the past
    snaps: int = 0  # first fix + re-snaps


@dataclass(frozen=True)
class _Aux:
    """Filter state beside x and P that a replay must restore."""

    yaw_offset_rad: float = 0.0
    vision_locked: bool = False
    last_fix_t_s: float | None = None
    vision_height: tuple[float, float] | None = None  # (t, z) of the last accepted fix
    rejections_in_row: int = 0
    frame_resets: int = 0
    last_nav: NavSample | None = None


@dataclass
class _Entry:
    t_s: float
    order: int
    kind: str  # "nav" | "fix"
    payload: NavSample | MarkerFix
    outcome: str | None = None  # what applying it did last time (for the counters)
    snapshot: tuple | None = field(default=None, repr=False)  # (t, x, P, aux) after it

    @property
    def key(self) -> tuple[float, int, int]:
        # Equal capture times: navdata first, then arrival order, whatever order they arrive in.
        return (self.t_s, 0 if self.kind == "nav" else 1, self.order)


class ReferenceEstimator:
    """Position and velocity of the drone in G from navdata and marker fixes (times = capture times)."""

    def __init__(self, params: EstimatorParams, control: ControlParams):
        self.params = params
        p = params
        self._kf = KalmanFilter(dim_x=6, dim_z=4)  # navdata updates, eq. 10
        self._kf_xy = KalmanFilter(dim_x=6, dim_z=2)  # vision x, y
        self._kf_xyz = KalmanFilter(dim_x=6, dim_z=3)  # vision x, y, z (fused height)
        guess_x, guess_y = control.marker_guess_m
        # The takeoff point relative to the marker, in the assumed G.
        self._kf.x = np.array([-guess_x, -guess_y, 0.0, 0.0, 0.0, 0.0])
        self._kf.P = np.diag([p.initial_position_std_m**2] * 3 + [p.initial_velocity_std_m_s**2] * 3)
        self._kf.H = _H_NAVDATA
        self._kf.R = np.diag(p.r_navdata)
        self._t: float | None = None
        self._aux = _Aux()
        self._base: tuple = (None, self._kf.x.copy(), self._kf.P.copy(), self._aux)
        self._entries: list[_Entry] = []
        self._order = 0
        self._nav_yaw: list[tuple[float, float]] = []  # (t, navdata yaw), sorted, bounded
        self.counters = EstimatorCounters()

    # -- inputs -----------------------------------------------------------------------------------

    def add_navdata(self, sample: NavSample) -> None:
        values = (sample.t_capture_s, sample.roll_rad, sample.pitch_rad, sample.yaw_rad, sample.height_m,
                  *sample.velocity_body_m_s)
        if not all(math.isfinite(v) for v in values):
            return
        self.counters.navdata += 1
        bisect.insort(self._nav_yaw, (sample.t_capture_s, sample.yaw_rad))
        if len(self._nav_yaw) > self.params.history_max_entries:
            del self._nav_yaw[0]
        self._add(sample.t_capture_s, "nav", sample)

    def add_marker_fix(self, fix: MarkerFix) -> None:
        values = (fix.t_capture_s, fix.yaw_rad, *np.asarray(fix.position_g_m, dtype=float))
        if not all(math.isfinite(v) for v in values):
            return
        self.counters.fixes += 1
        self._add(fix.t_capture_s, "fix", fix)

    # -- outputs ----------------------------------------------------------------------------------

    def predict(self, t_s: float) -> Estimate:
        """The estimate extrapolated to `t_s` (the filter itself is unchanged)."""
        x, cov = self._kf.x.copy(), self._kf.P.copy()
        if self._t is not None and t_s != self._t:
            dt = t_s - self._t
            f = _transition(dt)
            x = f @ x
            if dt > 0:
                cov = f @ cov @ f.T + self._process_noise(dt)
        aux = self._aux
        nav = aux.last_nav
        yaw_nav = nav.yaw_rad if nav is not None else 0.0
        if nav is not None:
            yaw_nav += self._nav_yaw_rate() * min(max(t_s - nav.t_capture_s, 0.0), self.params.marker_timeout_s)
        visible = aux.last_fix_t_s is not None and t_s - aux.last_fix_t_s <= self.params.marker_timeout_s
        return Estimate(
            t_s=float(t_s),
            position_g_m=x[:3],
            velocity_g_m_s=x[3:],
            yaw_rad=wrap_angle(yaw_nav + aux.yaw_offset_rad),
            covariance=cov,
            marker_visible=bool(visible),
            last_fix_t_s=aux.last_fix_t_s,
            vision_locked=aux.vision_locked,
            frame_resets=aux.frame_resets,
            roll_rad=nav.roll_rad if nav is not None else 0.0,
            pitch_rad=nav.pitch_rad if nav is not None else 0.0,
        )

    def estimate(self, now_s: float) -> Estimate:
        """The estimate at `now_s` (the newest capture time is older than now by the navdata delay)."""
        return self.predict(now_s)

    def estimate_for_command(self, now_s: float) -> Estimate:
        """Where the drone will be when a command sent now takes effect."""
        return self.predict(now_s + self.params.command_delay_s)

    @property
    def t_s(self) -> float | None:
        """Time of the filter's state (the newest measurement's capture time)."""
        return self._t

    @property
    def yaw_offset_rad(self) -> float:
        return self._aux.yaw_offset_rad

    @property
    def vision_locked(self) -> bool:
        return self._aux.vision_locked

    # -- history ----------------------------------------------------------------------------------

    def _add(self, t_s: float, kind: str, payload) -> None:
        self._order += 1
        if not self.params.delay_compensation:
            # The baseline: each measurement stamped with its arrival time, as if it were current.
            t_s += self.params.video_delay_s if kind == "fix" else self.params.navdata_delay_s
            if self._t is not None:
                t_s = max(t_s, self._t)
        entry = _Entry(t_s, self._order, kind, payload)
        key = entry.key
        if not self._entries or key > self._entries[-1].key:
            self._entries.append(entry)
            self._apply(entry)
        else:
            base_t = self._base[0]
            if base_t is not None and t_s < base_t:
                self.counters.too_late += 1
                return
            index = bisect.bisect_right([e.key for e in self._entries], key)
            self._entries.insert(index, entry)
            self.counters.replays += 1
            self._restore(self._entries[index - 1].snapshot if index > 0 else self._base)
            for later in self._entries[index:]:
                self._apply(later)
        self._trim()

    def _restore(self, snapshot: tuple | None) -> None:
        assert snapshot is not None, "every applied entry keeps its snapshot"
        t, x, cov, aux = snapshot
        self._t = t
        self._kf.x = x.copy()
        self._kf.P = cov.copy()
        self._aux = aux

    def _trim(self) -> None:
        newest = self._entries[-1].t_s
        limit = self.params.history_max_entries
        while len(self._entries) > limit or (
            len(self._entries) > 1 and self._entries[0].t_s < newest - self.params.history_s
        ):
            dropped = self._entries.pop(0)
            assert dropped.snapshot is not None, "every applied entry keeps its snapshot"
            self._base = dropped.snapshot

    # -- the filter -------------------------------------------------------------------------------

    def _process_noise(self, dt: float) -> np.ndarray:
        scale = dt / self.params.q_reference_dt_s
        return np.diag([self.params.q_position] * 3 + [self.params.q_velocity] * 3) * scale

    def _predict_to(self, t_s: float) -> None:
        if self._t is None:
            self._t = t_s
            return
        dt = t_s - self._t
        if dt > 0:
            self._kf.predict(F=_transition(dt), Q=self._process_noise(dt))
            self._t = t_s

    def _apply(self, entry: _Entry) -> None:
        self._predict_to(entry.t_s)
        payload = entry.payload
        if isinstance(payload, NavSample):
            outcome = self._apply_navdata(payload)
        else:
            outcome = self._apply_fix(payload)
        self._count(entry.outcome, outcome)
        entry.outcome = outcome
        entry.snapshot = (self._t, self._kf.x.copy(), self._kf.P.copy(), self._aux)

    def _count(self, before: str | None, after: str) -> None:
        if before == after:
            return
        c = self.counters
        for outcome, sign in ((before, -1), (after, +1)):
            for part in (outcome or "").split("+"):
                if part == "nav_rejected":
                    c.rejected_navdata += sign
                elif part == "fix_rejected":
                    c.rejected_fixes += sign
                elif part == "fix_fused":
                    c.fixes_fused += sign
                elif part == "snap":
                    c.snaps += sign
                    c.fixes_fused += sign
                elif part == "yaw_rejected":
                    c.rejected_yaw += sign

    def _gate_and_update(self, kf: KalmanFilter, z: np.ndarray, h: np.ndarray, r: np.ndarray, gate: float) -> bool:
        x, cov = self._kf.x, self._kf.P
        innovation = z - h @ x
        s = h @ cov @ h.T + r
        if float(innovation @ np.linalg.solve(s, innovation)) > gate:
            return False
        kf.x, kf.P = x, cov
        kf.update(z, R=r, H=h)
        self._kf.x, self._kf.P = kf.x, kf.P
        return True

    def _apply_navdata(self, nav: NavSample) -> str:
        p = self.params
        aux = self._aux
        yaw_g = nav.yaw_rad + aux.yaw_offset_rad
        velocity_g = ground_from_body(nav.roll_rad, nav.pitch_rad, yaw_g) @ np.asarray(nav.velocity_body_m_s)  # eq. 9
        height = nav.height_m
        if p.height_mode == "paper_eq23" and aux.vision_height is not None:
            t_v, z_v = aux.vision_height
            if nav.t_capture_s - t_v <= p.eq23_max_vision_age_s:
                height = p.height_weight_ultrasound * nav.height_m + p.height_weight_vision * z_v  # eq. 23
        z = np.array([height, *velocity_g])
        self._aux = replace(aux, last_nav=nav)
        ok = self._gate_and_update(self._kf, z, _H_NAVDATA, np.diag(p.r_navdata), p.gate_chi2_navdata)
        return "nav_fused" if ok else "nav_rejected"

    def _nav_yaw_at(self, t_s: float) -> float:
        """Navdata yaw at a fix's capture time, from the reports captured up to it only (so the
        answer does not depend on whether later reports arrived first), extrapolated by their rate."""
        samples = self._nav_yaw
        i = bisect.bisect_right(samples, (t_s, math.inf))
        if i == 0:
            return samples[0][1] if samples else 0.0
        t1, y1 = samples[i - 1]
        if i < 2:
            return y1
        t0, y0 = samples[i - 2]
        rate = wrap_angle(y1 - y0) / (t1 - t0) if t1 > t0 else 0.0
        return y1 + rate * min(t_s - t1, self.params.marker_timeout_s)

    def _nav_yaw_rate(self) -> float:
        """The heading's rate over the last two navdata reports (to extrapolate yaw to now)."""
        if len(self._nav_yaw) < 2:
            return 0.0
        (t0, y0), (t1, y1) = self._nav_yaw[-2], self._nav_yaw[-1]
        return wrap_angle(y1 - y0) / (t1 - t0) if t1 > t0 else 0.0

    def _vision_noise(self, height_m: float) -> tuple[float, float]:
        p = self.params
        h = max(height_m, 0.0)
        return max(p.vision_min_std_m, p.vision_lateral_std_per_m * h), max(
            p.vision_min_std_m, p.vision_height_std_per_m * h
        )

    def _turn_velocity(self, angle_rad: float) -> None:
        """Re-express the velocity after the assumed G turned by `angle_rad` about z."""
        if angle_rad == 0.0:
            return
        t = np.eye(6)
        t[3:, 3:] = rot_z(angle_rad)
        self._kf.x = t @ self._kf.x
        self._kf.P = t @ self._kf.P @ t.T

    def _apply_fix(self, fix: MarkerFix) -> str:
        p = self.params
        aux = self._aux
        position = np.asarray(fix.position_g_m, dtype=np.float64)
        sigma_lateral, sigma_height = self._vision_noise(position[2])
        yaw_nav = self._nav_yaw_at(fix.t_capture_s)
        fused_height = p.height_mode == "fused"
        if not aux.vision_locked or aux.rejections_in_row >= p.resnap_after_rejections:
            return self._snap(fix, position, yaw_nav, sigma_lateral, sigma_height)
        outcome = []
        yaw_error = wrap_angle(fix.yaw_rad - yaw_nav - aux.yaw_offset_rad)
        if abs(yaw_error) > p.yaw_gate_rad:
            outcome.append("yaw_rejected")
        else:
            step = p.yaw_offset_gain * yaw_error
            self._turn_velocity(step)
            aux = replace(aux, yaw_offset_rad=wrap_angle(aux.yaw_offset_rad + step))
        if fused_height:
            kf, h, z = self._kf_xyz, np.hstack([np.eye(3), np.zeros((3, 3))]), position
            r = np.diag([sigma_lateral**2, sigma_lateral**2, sigma_height**2])
        else:
            kf, h, z = self._kf_xy, np.hstack([np.eye(2), np.zeros((2, 4))]), position[:2]
            r = np.diag([sigma_lateral**2, sigma_lateral**2])
        self._aux = aux
        if self._gate_and_update(kf, z, h, r, p.gate_chi2_vision):
            self._aux = replace(
                aux,
                last_fix_t_s=fix.t_capture_s,
                vision_height=(fix.t_capture_s, float(position[2])),
                rejections_in_row=0,
            )
            outcome.append("fix_fused")
        else:
            self._aux = replace(aux, rejections_in_row=aux.rejections_in_row + 1)
            outcome.append("fix_rejected")
        return "+".join(outcome)

    def _snap(
        self, fix: MarkerFix, position: np.ndarray, yaw_nav: float, sigma_lateral: float, sigma_height: float
    ) -> str:
        """Adopt the fix as the truth about G: position reset, velocity turned, no transient."""
        aux = self._aux
        offset = wrap_angle(fix.yaw_rad - yaw_nav)
        self._turn_velocity(wrap_angle(offset - aux.yaw_offset_rad))
        x, cov = self._kf.x.copy(), self._kf.P.copy()
        axes = 3 if self.params.height_mode == "fused" else 2
        x[:axes] = position[:axes]
        cov[:axes, :] = 0.0
        cov[:, :axes] = 0.0
        variances = [sigma_lateral**2, sigma_lateral**2, sigma_height**2][:axes]
        cov[np.arange(axes), np.arange(axes)] = variances
        self._kf.x, self._kf.P = x, cov
        self._aux = replace(
            aux,
            yaw_offset_rad=offset,
            vision_locked=True,
            last_fix_t_s=fix.t_capture_s,
            vision_height=(fix.t_capture_s, float(position[2])),
            rejections_in_row=0,
            frame_resets=aux.frame_resets + 1,
        )
        return "snap"


def _transition(dt: float) -> np.ndarray:
    f = np.eye(6)
    f[:3, 3:] = dt * np.eye(3)  # eq. 4
    return f


# ---------------------------------------------------------------------------------------------
# The tests.
# ---------------------------------------------------------------------------------------------

import dataclasses  # noqa: E402

import pytest  # noqa: E402

from autoland.bench.flight_script import fly, landing_flight  # noqa: E402
from autoland.estimation import kalman  # noqa: E402
from autoland.params import load_config  # noqa: E402

CONFIG = load_config()
TOLERANCE = 1e-9


def _same_estimate(new, old) -> None:
    assert new.t_s == old.t_s
    for name in ("position_g_m", "velocity_g_m_s", "covariance"):
        np.testing.assert_allclose(getattr(new, name), getattr(old, name), rtol=0, atol=TOLERANCE, err_msg=name)
    assert abs(wrap_angle(new.yaw_rad - old.yaw_rad)) <= TOLERANCE
    for name in ("marker_visible", "last_fix_t_s", "vision_locked", "frame_resets", "roll_rad", "pitch_rad"):
        assert getattr(new, name) == getattr(old, name), name


class _Twins:
    """Feeds one measurement stream to the new and the reference estimator and compares every
    answer. `disturb` may rewrite measurements (outliers to exercise the gates), the same for both."""

    def __init__(self, params, control=CONFIG.control, disturb=None):
        self.new = kalman.LandingEstimator(params, control.marker_guess_m)
        self.old = ReferenceEstimator(params, control)
        self.disturb = disturb or (lambda kind, k, item: item)
        self.navdata = self.fixes = self.compared = 0

    def add_navdata(self, sample):
        sample = self.disturb("nav", self.navdata, sample)
        self.navdata += 1
        self.new.add_navdata(sample)
        self.old.add_navdata(sample)
        self._compare_state()

    def add_marker_fix(self, fix):
        fix = self.disturb("fix", self.fixes, fix)
        self.fixes += 1
        self.new.add_marker_fix(fix)
        self.old.add_marker_fix(fix)
        self._compare_state()

    def estimate(self, now_s):
        return self._both("estimate", now_s)

    def predict(self, t_s):
        return self._both("predict", t_s)

    def _both(self, name, t_s):
        new, old = getattr(self.new, name)(t_s), getattr(self.old, name)(t_s)
        _same_estimate(new, old)
        self.compared += 1
        return new

    def _compare_state(self):
        assert self.new.t_s == self.old.t_s
        assert abs(wrap_angle(self.new.yaw_offset_rad - self.old.yaw_offset_rad)) <= TOLERANCE
        assert self.new.vision_locked == self.old.vision_locked
        assert dataclasses.asdict(self.new.counters) == dataclasses.asdict(self.old.counters)
        assert len(self.new._entries) == len(self.old._entries)
        model = self.new.kalman_filter  # x and P synced on request only
        np.testing.assert_allclose(model.x.reshape(6), self.old._kf.x.reshape(6), rtol=0, atol=TOLERANCE)
        np.testing.assert_allclose(model.P, self.old._kf.P, rtol=0, atol=TOLERANCE)


def _synthetic_fixes(seed: int):
    rng = np.random.default_rng(seed)

    def source(truth, nav):
        z = truth.position_g_m[2]
        if z < 0.3 or np.hypot(*truth.position_g_m[:2]) > 0.35 * z:
            return None  # not in view
        position = truth.position_g_m + rng.normal(0.0, [0.005 * z, 0.005 * z, 0.008 * z])
        camera = position + rng.normal(0.0, 0.002, 3)
        yaw = wrap_angle(truth.yaw_rad + rng.normal(0.0, 0.01))
        return MarkerFix(truth.t_s, position, camera, truth.roll_rad, truth.pitch_rad, yaw, np.zeros((4, 2)), 0.1,
                         (320.0, 180.0))

    return source


def _outliers(kind, k, item):
    """Wild navdata now and then; fixes off by 1 m, a run of them (re-snap), yaw off by 1 rad."""
    if kind == "nav" and k % 41 == 40:
        return dataclasses.replace(item, velocity_body_m_s=(12.0, -9.0, 0.0))
    if kind == "fix" and 150 <= k < 160:
        return dataclasses.replace(item, position_g_m=item.position_g_m + np.array([3.0, -2.0, 0.0]))
    if kind == "fix" and k % 29 == 28:
        return dataclasses.replace(item, position_g_m=item.position_g_m + np.array([1.0, -0.8, 0.0]))
    if kind == "fix" and k % 37 == 36:
        return dataclasses.replace(item, yaw_rad=wrap_angle(item.yaw_rad + 1.0))
    return item


def _flight(params, seed, disturb=None, **timing):
    twins = _Twins(params, disturb=disturb)
    fly(twins, landing_flight(), _synthetic_fixes(seed), seed=seed, **timing)
    assert twins.compared > 1000
    return twins


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_seeded_landing_flight_matches_the_reference(seed):
    twins = _flight(CONFIG.estimator, seed)
    c = twins.new.counters
    assert c.replays > 200 and c.fixes_fused > 500  # late fixes inserted and the history re-applied


@pytest.mark.slow
@pytest.mark.parametrize("height_mode", ["paper_eq23", "fused"])
def test_gates_rejections_and_resnaps_match_the_reference(height_mode):
    params = dataclasses.replace(CONFIG.estimator, height_mode=height_mode)
    twins = _flight(params, 3, disturb=_outliers)
    c = twins.new.counters
    assert c.rejected_navdata > 0 and c.rejected_fixes > 5 and c.rejected_yaw > 0 and c.snaps >= 2


@pytest.mark.slow
def test_fusing_on_arrival_matches_the_reference():
    params = dataclasses.replace(CONFIG.estimator, delay_compensation=False)
    twins = _flight(params, 4, disturb=_outliers)
    assert twins.new.counters.replays == 0 and twins.new.counters.fixes_fused > 300


@pytest.mark.slow
def test_short_history_too_late_and_trimmed_match_the_reference():
    """Delays beyond the history: fixes dropped as too late; the history trimmed by count."""
    params = dataclasses.replace(CONFIG.estimator, history_s=0.12, history_max_entries=8)
    twins = _flight(params, 5, video_delay_s=0.2, navdata_delay_s=0.01)
    c = twins.new.counters
    assert c.too_late > 50 and c.fixes_fused > 50 and len(twins.new._entries) <= 8


def _random_block_filter(rng):
    """A filterpy KalmanFilter with a random state and a random P of the estimator's block structure."""
    kf = KalmanFilter(dim_x=6, dim_z=4)
    kf.x = rng.normal(0.0, 1.0, 6)
    cov = np.zeros((6, 6))
    for index in ((0, 1, 3, 4), (2, 5)):
        a = rng.normal(0.0, 0.3, (len(index), len(index)))
        cov[np.ix_(index, index)] = a @ a.T + 0.01 * np.eye(len(index))
    kf.P = cov
    return kf


@pytest.mark.parametrize("seed", range(20))
def test_closed_forms_equal_filterpys_generic_predict_and_update(seed):
    rng = np.random.default_rng(seed)
    kf = _random_block_filter(rng)
    state = kalman.state_from_filter(kf.x, kf.P)
    # predict: eq. 4's F, eq. 7's Q
    dt, qp, qv = rng.uniform(0.001, 0.2), rng.uniform(0, 0.5), rng.uniform(0, 0.5)
    f = np.eye(6)
    f[:3, 3:] = dt * np.eye(3)
    kf.predict(F=f, Q=np.diag([qp] * 3 + [qv] * 3))
    state = kalman.predict_state(state, dt, qp, qv)
    for a, b in zip(kalman.filter_from_state(state), (kf.x, kf.P), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    # the yaw correction's rotation of (vx, vy)
    angle = rng.uniform(-0.5, 0.5)
    turn = np.eye(6)
    turn[3:, 3:] = rot_z(angle)
    kf.x, kf.P = turn @ kf.x, turn @ kf.P @ turn.T
    state = kalman.turn_velocity(state, angle)
    # navdata, then vision x y, then vision x y z: each filterpy's update with its H and R
    r = tuple(rng.uniform(0.01, 0.2, 4))
    z = kf.x[2:] + rng.normal(0.0, 0.1, 4)
    updated = kalman.update_navdata(state, tuple(z), r, gate=1e9)
    chi2 = (z - kf.x[2:]) @ np.linalg.solve(kf.P[2:, 2:] + np.diag(r), z - kf.x[2:])
    assert kalman.update_navdata(state, tuple(z), r, gate=chi2 * (1 - 1e-9)) is None  # the same chi-square
    assert kalman.update_navdata(state, tuple(z), r, gate=chi2 * (1 + 1e-9)) is not None
    kf.update(z, R=np.diag(r), H=kalman._H_NAVDATA)
    state = updated
    for h in (kalman._H_VISION_XY, kalman._H_VISION_XYZ):
        m = h.shape[0]
        variances = tuple(rng.uniform(1e-4, 1e-2, m))
        position = h @ kf.x + rng.normal(0.0, 0.05, m)
        state = kalman.update_vision(state, tuple(position), variances, gate=1e9)
        vision = KalmanFilter(dim_x=6, dim_z=m)
        vision.x, vision.P = kf.x, kf.P
        vision.update(position, R=np.diag(variances), H=h)
        kf.x, kf.P = vision.x, vision.P
    for a, b in zip(kalman.filter_from_state(state), (kf.x, kf.P), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
