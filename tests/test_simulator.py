"""Tests for the ESIM-style event simulator, against analytic scenes whose events can be predicted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from einexus.data.simulator import EventBatch, SimulationStats, SimulatorParams, simulate_events
from einexus.errors import ConfigError

H, W = 24, 32
LO, HI = 0.05, 0.8


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * z))


def _bar_irradiance(x: np.ndarray, t: np.ndarray | float, speed: float, x0: float = -6.0) -> np.ndarray:
    """A bright bar of width 8 px with soft (1 px) edges moving right: ON events ahead, OFF events behind."""
    a = x0 + speed * t
    return LO + (HI - LO) * (_sigmoid((x - a) / 1.0) - _sigmoid((x - a - 8.0) / 1.0))


def _bar_render(speed: float):
    cols = np.broadcast_to(np.arange(W, dtype=np.float64), (H, W))
    return lambda t: _bar_irradiance(cols, t, speed)


def _edge_render(speed: float, t_move: float = 0.0, width: float = 0.7):
    """A sharp-ish step (dark -> bright) that starts moving at ``t_move`` and then translates at ``speed``."""
    cols = np.broadcast_to(np.arange(W, dtype=np.float64), (H, W))

    def render(t: float) -> np.ndarray:
        pos = 4.0 + speed * max(t - t_move, 0.0)
        return LO + (HI - LO) * _sigmoid((pos - cols) / width)

    return render


def _pixel_sorted(ev: EventBatch) -> tuple[np.ndarray, np.ndarray]:
    """Flat pixel index and time of every event, ordered by (pixel, t)."""
    flat = ev.y.astype(np.int64) * W + ev.x
    order = np.lexsort((ev.t, flat))
    return flat[order], ev.t[order]


def test_moving_bar_polarity_matches_sign_of_log_change():
    params = SimulatorParams(noise_rate_hz=0.0)
    speed = 40.0
    ev, stats = simulate_events(_bar_render(speed), 0.0, 0.6, params, np.random.default_rng(0))

    assert len(ev) > 500
    assert stats.num_noise_events == 0
    assert set(np.unique(ev.p).tolist()) == {-1, 1}
    delta = 1e-3
    x = ev.x.astype(np.float64)
    change = np.log(_bar_irradiance(x, ev.t + delta, speed) + params.log_eps) - np.log(
        _bar_irradiance(x, ev.t - delta, speed) + params.log_eps
    )
    assert np.all(np.sign(change) == ev.p)
    # Every row sees the same bar, so every row has events.
    assert set(np.unique(ev.y).tolist()) == set(range(H))


@pytest.mark.parametrize(("max_fraction", "max_step_s"), [(0.5, 5e-3), (3.0, 0.5)])
def test_uniform_brightening_matches_analytic_counts_and_times(max_fraction: float, max_step_s: float):
    # I(t) = I0 exp(a t): log I rises at rate a, so each pixel fires ~ a T / C ON events at known times.
    # max_fraction=3 with long steps makes several crossings per pixel per step.
    rate, duration, eps = 2.0, 0.5, 1e-5
    params = SimulatorParams(
        contrast_mismatch=0.0,
        noise_rate_hz=0.0,
        log_eps=eps,
        max_fraction=max_fraction,
        max_step_s=max_step_s,
    )
    i0 = np.random.default_rng(1).uniform(0.05, 0.2, size=(H, W))
    ev, stats = simulate_events(
        lambda t: i0 * np.exp(rate * t), 0.0, duration, params, np.random.default_rng(0)
    )

    assert np.all(ev.p == 1)
    c = float(np.float32(params.contrast_pos))
    l0 = np.log(i0 + eps)
    expected = np.floor((np.log(i0 * math.exp(rate * duration) + eps) - l0) / c).astype(np.int64)
    assert expected.min() >= 4
    counts = np.bincount(ev.y.astype(np.int64) * W + ev.x, minlength=H * W).reshape(H, W)
    assert np.abs(counts - expected).max() <= 1  # float32 log intensity can flip a level sitting at T
    assert np.mean(counts == expected) > 0.98
    assert abs(int(counts.sum()) - int(expected.sum())) <= 0.01 * expected.sum()

    # k-th event of a pixel: I0 exp(a t) + eps = exp(l0 + k C)
    flat, t = _pixel_sorted(ev)
    first = np.r_[0, np.flatnonzero(np.diff(flat)) + 1]
    k = np.arange(len(flat)) - np.repeat(first, np.diff(np.r_[first, len(flat)])) + 1
    i0_f, l0_f = i0.ravel()[flat], l0.ravel()[flat]
    t_expected = np.log((np.exp(l0_f + k * c) - eps) / i0_f) / rate
    assert np.abs(t - t_expected).max() < 2e-5
    if max_fraction > 1:
        accepted_steps = stats.num_renders - 1 - stats.num_rejected_steps
        assert accepted_steps < expected.min()  # really several crossings per step


def test_constant_image_gives_background_noise_only():
    rate, duration = 20.0, 0.5
    params = SimulatorParams(noise_rate_hz=rate)
    ev, stats = simulate_events(
        lambda t: np.full((H, W), 0.5), 0.0, duration, params, np.random.default_rng(3)
    )

    mean = rate * H * W * duration
    assert abs(len(ev) - mean) < 5 * math.sqrt(mean)
    assert stats.num_noise_events == stats.num_events == len(ev)
    assert 0.45 < np.mean(ev.p == 1) < 0.55
    assert set(np.unique(ev.p).tolist()) == {-1, 1}
    assert ev.t.min() >= 0.0 and ev.t.max() < duration
    # A static scene is sampled at max_step_s and never rejected.
    assert stats.num_rejected_steps == 0
    assert stats.num_renders == 1 + math.ceil(duration / params.max_step_s - 1e-9)
    assert stats.max_step_fraction_seen == 0.0


class _RecordingRender:
    """Wraps a render callback and remembers every call, so the step control can be checked from outside."""

    def __init__(self, render):
        self.render = render
        self.times: list[float] = []
        self.frames: list[np.ndarray] = []

    def __call__(self, t: float) -> np.ndarray:
        self.times.append(t)
        frame = self.render(t)
        self.frames.append(frame)
        return frame


def _check_step_control(rec: _RecordingRender, params: SimulatorParams, stats, t_start, t_end) -> float:
    """Rebuild the accepted steps from the call log; return their max |dlog I| / C (mismatch must be 0)."""
    times = np.array(rec.times)
    assert len(times) == stats.num_renders
    assert times[0] == t_start and times[-1] == t_end
    assert times.max() <= t_end  # never overshoots
    # A rejected render is followed by a retry at an earlier time; an accepted one by a later time.
    rejected = np.r_[times[1:] < times[:-1], False]
    assert int(rejected.sum()) == stats.num_rejected_steps
    accepted = np.flatnonzero(~rejected)
    steps = np.diff(times[accepted])
    assert np.all(steps > 0)
    assert np.all(steps <= params.max_step_s + params.min_step_s)  # + the sliver folded into the last one
    # Growth is at most x2 per accepted step, and none right after a rejection.
    after_rejection = rejected[accepted[1:-1] - 1]
    growth = np.where(after_rejection, 1.0, 2.0)
    assert np.all(steps[1:] <= growth * steps[:-1] + params.min_step_s)
    logs = [np.log(rec.frames[i] + params.log_eps) for i in accepted]
    return max(
        float(np.abs(b - a).max()) / params.contrast_pos for a, b in zip(logs[:-1], logs[1:], strict=True)
    )


def test_adaptive_steps_bound_change_and_follow_speed():
    params = SimulatorParams(noise_rate_hz=0.0, contrast_mismatch=0.0, max_fraction=0.5)
    renders = {}
    for speed in (100.0, 400.0):
        rec = _RecordingRender(_edge_render(speed))
        ev, stats = simulate_events(rec, 0.0, 0.05, params, np.random.default_rng(0))
        assert len(ev) > 0
        assert stats.num_forced_steps == 0
        assert stats.max_step_fraction_seen <= params.max_fraction
        seen = _check_step_control(rec, params, stats, 0.0, 0.05)
        assert seen <= params.max_fraction * (1 + 1e-5)
        assert seen == pytest.approx(stats.max_step_fraction_seen, rel=1e-4)
        assert stats.max_step_fraction_seen > 0.7 * params.max_fraction  # steps are not needlessly small
        assert stats.num_rejected_steps <= 0.1 * stats.num_renders  # renders are not wasted
        renders[speed] = stats.num_renders
    assert renders[400.0] > 2.5 * renders[100.0]


def test_sudden_motion_is_caught_by_rejection():
    # Static for 20 ms (so steps grow to max_step_s), then a fast edge: the first long step must be rejected.
    params = SimulatorParams(noise_rate_hz=0.0, contrast_mismatch=0.0, max_fraction=0.5)
    rec = _RecordingRender(_edge_render(600.0, t_move=0.02))
    ev, stats = simulate_events(rec, 0.0, 0.04, params, np.random.default_rng(0))
    assert stats.num_rejected_steps >= 1
    assert stats.num_forced_steps == 0
    assert _check_step_control(rec, params, stats, 0.0, 0.04) <= params.max_fraction * (1 + 1e-5)
    assert ev.t.min() >= 0.02 - 1e-12


def test_steps_grow_at_most_twofold_when_motion_stops():
    params = SimulatorParams(noise_rate_hz=0.0, contrast_mismatch=0.0)
    render = _edge_render(600.0)
    rec = _RecordingRender(lambda t: render(min(t, 0.01)))  # fast until 10 ms, then frozen
    _, stats = simulate_events(rec, 0.0, 0.05, params, np.random.default_rng(0))
    _check_step_control(rec, params, stats, 0.0, 0.05)
    times = np.array(rec.times)
    frozen = np.diff(times[times >= 0.01])
    assert frozen.max() == pytest.approx(params.max_step_s)  # it does get back to long steps ...
    assert np.sum(frozen < params.max_step_s * 0.99) >= 3  # ... but only by doubling


def test_min_step_is_accepted_even_if_change_is_too_large():
    # A jump in the image cannot be resolved by shorter steps: the step at min_step_s is forced through.
    params = SimulatorParams(noise_rate_hz=0.0, refractory_s=0.0, min_step_s=1e-4, contrast_mismatch=0.0)
    ev, stats = simulate_events(
        lambda t: np.full((H, W), 0.1 if t < 0.01 else 0.8), 0.0, 0.02, params, np.random.default_rng(0)
    )
    assert stats.num_forced_steps == 1
    assert stats.max_step_fraction_seen > params.max_fraction
    # log(0.801/0.101) / 0.2 = 10.35: 10 crossings per pixel, all inside that one step
    counts = np.bincount(ev.y.astype(np.int64) * W + ev.x, minlength=H * W)
    assert np.all(counts == 10)
    assert np.all(ev.p == 1)
    assert np.ptp(ev.t) <= params.min_step_s * (1 + 1e-6)


def test_refractory_period_drops_events_but_reference_still_moves():
    base = dict(noise_rate_hz=0.0, max_fraction=3.0, max_step_s=0.5)  # several crossings per step
    render = _bar_render(150.0)
    free, free_stats = simulate_events(
        render, 0.0, 0.2, SimulatorParams(refractory_s=0.0, **base), np.random.default_rng(5)
    )
    refractory = 2e-3
    ev, stats = simulate_events(
        render, 0.0, 0.2, SimulatorParams(refractory_s=refractory, **base), np.random.default_rng(5)
    )

    flat, t = _pixel_sorted(ev)
    same_pixel = flat[1:] == flat[:-1]
    assert np.all(np.diff(t)[same_pixel] >= refractory)
    # Without refractory period some pixels do fire faster than that, so the assertion above had work to do.
    flat_free, t_free = _pixel_sorted(free)
    assert np.any(np.diff(t_free)[flat_free[1:] == flat_free[:-1]] < refractory)
    assert stats.num_refractory_dropped > 0 and free_stats.num_refractory_dropped == 0
    # Dropping does not hold the reference back, so the kept events are exactly a subset of the free run.
    assert len(free) - len(ev) == stats.num_refractory_dropped
    kept = set(zip(flat.tolist(), t.tolist(), strict=True))
    assert kept <= set(zip(flat_free.tolist(), t_free.tolist(), strict=True))


def test_same_seed_is_byte_identical_and_other_seed_differs():
    params = SimulatorParams(noise_rate_hz=5.0)
    runs = [
        simulate_events(_bar_render(60.0), 0.0, 0.3, params, np.random.default_rng(s))[0] for s in (7, 7, 8)
    ]
    a, b, c = runs
    for name in ("x", "y", "t", "p"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
    assert len(a) != len(c) or any(getattr(a, n).tobytes() != getattr(c, n).tobytes() for n in "xytp")


def test_output_layout_and_order():
    ev, stats = simulate_events(
        _bar_render(60.0), 0.0, 0.3, SimulatorParams(noise_rate_hz=5.0), np.random.default_rng(0)
    )
    assert isinstance(stats, SimulationStats)
    assert (ev.x.dtype, ev.y.dtype, ev.t.dtype, ev.p.dtype) == (np.uint16, np.uint16, np.float64, np.int8)
    assert len(ev) == stats.num_events == ev.x.size == ev.y.size == ev.p.size
    assert ev.x.max() < W and ev.y.max() < H
    assert stats.num_noise_events > 0
    assert stats.events_per_second == pytest.approx(len(ev) / 0.3)
    key_t, key_y, key_x = ev.t, ev.y.astype(np.int64), ev.x.astype(np.int64)
    order = np.lexsort((key_x, key_y, key_t))
    assert np.array_equal(order, np.arange(len(ev)))
    assert ev.t.min() >= 0.0 and ev.t.max() <= 0.3


def test_ties_in_time_are_ordered_by_row_then_column():
    # Identical pixels brightening together cross at identical times.
    params = SimulatorParams(noise_rate_hz=0.0, contrast_mismatch=0.0)
    ev, _ = simulate_events(lambda t: np.full((H, W), 0.1 + t), 0.0, 0.2, params, np.random.default_rng(0))
    assert len(ev) == H * W * int(np.log((0.3 + 1e-3) / (0.1 + 1e-3)) / np.float32(0.2))
    key = ev.t, ev.y.astype(np.int64) * W + ev.x
    assert np.all((np.diff(key[0]) > 0) | ((np.diff(key[0]) == 0) & (np.diff(key[1]) > 0)))


def test_empty_interval_and_progress_bar():
    ev, stats = simulate_events(
        lambda t: np.full((H, W), 0.5), 1.0, 1.0, SimulatorParams(), np.random.default_rng(0)
    )
    assert len(ev) == 0 and stats.num_renders == 1 and ev.t.dtype == np.float64
    ev, stats = simulate_events(
        _bar_render(60.0), 0.0, 0.05, SimulatorParams(), np.random.default_rng(0), True
    )
    assert len(ev) == stats.num_events


@pytest.mark.parametrize(
    "kwargs",
    [
        {"contrast_pos": 0.0},
        {"contrast_neg": -0.1},
        {"contrast_mismatch": -0.01},
        {"noise_rate_hz": float("nan")},
        {"max_fraction": 0.0},
        {"min_step_s": 1e-2, "max_step_s": 1e-3},
        {"log_eps": 0.0},
    ],
)
def test_bad_params_are_rejected(kwargs):
    with pytest.raises(ConfigError):
        SimulatorParams(**kwargs)


def test_bad_renders_are_rejected():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="shape"):
        simulate_events(lambda t: np.zeros((H, W + (t > 0))), 0.0, 0.01, SimulatorParams(), rng)
    with pytest.raises(ValueError, match="finite"):
        simulate_events(
            lambda t: np.full((H, W), np.nan if t > 0 else 0.5), 0.0, 0.01, SimulatorParams(), rng
        )
    with pytest.raises(ValueError, match="t_start"):
        simulate_events(lambda t: np.zeros((H, W)), 1.0, 0.0, SimulatorParams(), rng)


def test_threshold_mismatch_is_clipped():
    # Huge mismatch: ~40 % of the thresholds fall below 0.01 and are clipped there, so with log I rising by
    # 1.005 those pixels fire exactly 100 events and no pixel fires more.
    params = SimulatorParams(contrast_mismatch=1.0, noise_rate_hz=0.0, log_eps=1e-7)
    i0 = np.full((H, W), 0.2)
    ev, _ = simulate_events(lambda t: i0 * np.exp(1.005 * t), 0.0, 1.0, params, np.random.default_rng(0))
    counts = np.bincount(ev.y.astype(np.int64) * W + ev.x, minlength=H * W)
    assert counts.max() == 100
    assert np.sum(counts == 100) > 0.3 * H * W
    assert np.all(ev.p == 1)


def test_time_order_resolves_ties_across_chunks():
    from einexus.data.simulator import _order_by_time_then_pixel

    t = np.array([0.2, 0.1, 0.1, 0.3, 0.1])
    flat = np.array([5, 9, 3, 1, 4])
    order = _order_by_time_then_pixel(t, flat)
    assert order.tolist() == [2, 4, 1, 0, 3]
