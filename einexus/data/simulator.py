"""ESIM-style event simulator on log intensity, so synthetic event streams can come from any rendered scene.

The model follows ESIM (Rebecq et al., CoRL 2018):

* Each pixel keeps a reference log intensity, initialised to ``log(I(t_start) + log_eps)``.
* Between two accepted renders the log intensity of each pixel is interpolated linearly in time. Each time
  it reaches ``reference + C+`` (``reference - C-``) the pixel emits an ON (OFF) event at the interpolated
  crossing time and the reference moves by exactly ``+C+`` (``-C-``); a large change emits several events.
* Per-pixel thresholds carry an *additive* Gaussian mismatch (as in ESIM):
  ``C = contrast + contrast_mismatch * N(0, 1)``, clipped to at least 0.01, drawn once per simulation.
* Refractory period: a crossing closer than ``refractory_s`` to that pixel's previous *emitted* event is
  dropped, but the reference still moves (the pixel "saw" the change, it just could not report it).
* Background activity: independent per-pixel Poisson noise at ``noise_rate_hz``, random polarity, uniform
  times. Noise events are neither subject to the refractory period nor do they reset it.
* Render times are adaptive: the next step is predicted so that the largest per-pixel change is about
  ``max_fraction`` of that pixel's threshold; a render that overshoots is rejected and redone with a
  shorter step (unless the step is already ``min_step_s``). Rendering is the expensive part, so a step
  never grows by more than x2, and never grows right after a rejection.

Everything is vectorised over pixels; the only Python loops are over render steps and, within a step, over
the crossing index k (at most a handful when ``max_fraction`` <= 1).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from einexus.errors import ConfigError

__all__ = ["EventBatch", "SimulationStats", "SimulatorParams", "simulate_events"]

_MIN_CONTRAST = 0.01  # clip for thresholds, so mismatch can never make a pixel fire on a static scene
_STEP_SAFETY = 0.9  # aim slightly below max_fraction so a steady scene is not rejected on tiny speed-ups
_MAX_GROWTH = 2.0  # step growth factor limit between accepted renders


@dataclass(frozen=True)
class SimulatorParams:
    """Sensor and integrator settings; defaults are ESIM-like values for a DAVIS346-class sensor."""

    contrast_pos: float = 0.2  # C+, log-intensity increase per ON event
    contrast_neg: float = 0.2  # C-, log-intensity decrease per OFF event
    contrast_mismatch: float = 0.03  # std of the additive per-pixel threshold mismatch (clipped to >= 0.01)
    refractory_s: float = 5e-4  # minimum time between two emitted events of one pixel
    noise_rate_hz: float = 0.05  # background activity per pixel per second, random polarity
    max_fraction: float = 0.5  # no pixel's log intensity changes by more than this x its threshold per step
    # The step test applies to this quantile of the pixels' changes (1.0: every pixel). Below 1 it lets a
    # step through where a few pixels jump: an occlusion edge crossing a pixel centre is a discontinuity
    # that no step length resolves, and chasing it would force every step down to min_step_s.
    step_quantile: float = 1.0
    min_step_s: float = 1e-5  # shortest render step; a step this short is accepted even if it overshoots
    max_step_s: float = 5e-3  # longest render step, so slow scenes are still sampled
    log_eps: float = 1e-3  # log(I + eps), I linear irradiance in [0, 1]

    def __post_init__(self) -> None:
        positive = ("contrast_pos", "contrast_neg", "max_fraction", "min_step_s", "max_step_s", "log_eps")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(
                    name, f"must be a finite number > 0, got {value!r}", source="SimulatorParams"
                )
        for name in ("contrast_mismatch", "refractory_s", "noise_rate_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(
                    name, f"must be a finite number >= 0, got {value!r}", source="SimulatorParams"
                )
        if not 0.5 <= self.step_quantile <= 1.0:
            raise ConfigError(
                "step_quantile", f"must lie in [0.5, 1], got {self.step_quantile!r}", source="SimulatorParams"
            )
        if self.min_step_s > self.max_step_s:
            raise ConfigError(
                "min_step_s",
                f"must be <= max_step_s ({self.min_step_s!r} > {self.max_step_s!r})",
                source="SimulatorParams",
            )


@dataclass
class EventBatch:
    """Events as parallel arrays (column layout keeps sorting and slicing cheap): x, y, t [s], p (+1/-1)."""

    x: np.ndarray  # uint16 column
    y: np.ndarray  # uint16 row
    t: np.ndarray  # float64 seconds
    p: np.ndarray  # int8, +1 ON / -1 OFF

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @classmethod
    def empty(cls) -> EventBatch:
        """A batch with no events and the right dtypes, so callers never special-case 'no events'."""
        return cls(
            x=np.empty(0, np.uint16),
            y=np.empty(0, np.uint16),
            t=np.empty(0, np.float64),
            p=np.empty(0, np.int8),
        )


@dataclass
class SimulationStats:
    """What the integrator did, so step-size settings and cost can be judged."""

    num_renders: int  # calls to the render callback, rejected ones included
    num_rejected_steps: int  # renders thrown away because some pixel changed by more than max_fraction
    num_events: int  # all output events, noise included
    num_noise_events: int  # background-activity events among them
    max_step_fraction_seen: float  # largest max |dlog I| / C over accepted steps
    events_per_second: float  # num_events per *simulated* second
    num_forced_steps: int = 0  # accepted at min_step_s although the change exceeded max_fraction
    num_refractory_dropped: int = 0  # threshold crossings suppressed by the refractory period
    render_time_s: float = 0.0  # wall time spent inside the render callback
    wall_time_s: float = 0.0  # total wall time of simulate_events


def _log_irradiance(irradiance: np.ndarray, eps: float, out: np.ndarray) -> None:
    """out = log(irradiance + eps) in float32, in place, so a render costs no extra allocations."""
    np.add(irradiance, eps, out=out, casting="same_kind")
    np.log(out, out=out)


def _order_by_time_then_pixel(t: np.ndarray, flat_idx: np.ndarray) -> np.ndarray:
    """Permutation sorting by (t, y, x); cheap because the chunks arrive as nearly sorted runs in time.

    A stable timsort on t alone is near-linear on such input, and already orders ties correctly when tied
    events sit in one chunk in pixel order; only if some tie is out of pixel order is a full lexsort needed.
    """
    order = np.argsort(t, kind="stable")
    ts = t[order]
    tied = ts[1:] == ts[:-1]
    if tied.any():
        fs = flat_idx[order]
        if (tied & (fs[1:] < fs[:-1])).any():
            order = np.lexsort((flat_idx, t))
    return order


def simulate_events(
    render_irradiance: Callable[[float], np.ndarray],
    t_start: float,
    t_end: float,
    params: SimulatorParams,
    rng: np.random.Generator,
    progress: bool = False,
) -> tuple[EventBatch, SimulationStats]:
    """Simulate an event camera watching ``render_irradiance`` from ``t_start`` to ``t_end`` (seconds).

    ``render_irradiance(t)`` returns the LINEAR irradiance in [0, 1] as an (H, W) array (any float dtype);
    the simulator takes ``log(I + params.log_eps)`` itself so callers cannot disagree on the eps. It must
    be continuous in t (a renderer that quantises motion, e.g. ``cv2.remap``'s 1/32-px interpolation grid,
    changes in jumps that no step size resolves, and every jump costs a cascade of rejected renders down to
    ``min_step_s``). It is called at ``t_start`` first and ``t_end`` last, at increasing times except that
    after a rejected step the next call is earlier (a shorter step from the same accepted time).

    Returns the events sorted by (t, y, x) and the integrator statistics. The same ``rng`` state gives
    byte-identical output.
    """
    wall0 = time.perf_counter()
    t_start = float(t_start)
    t_end = float(t_end)
    if not (math.isfinite(t_start) and math.isfinite(t_end)) or t_end < t_start:
        raise ValueError(f"need finite t_start <= t_end, got {t_start!r}, {t_end!r}")

    render_time = 0.0

    def render(t: float) -> np.ndarray:
        nonlocal render_time
        r0 = time.perf_counter()
        irr = np.asarray(render_irradiance(t))
        render_time += time.perf_counter() - r0
        return irr

    first = render(t_start)
    if first.ndim != 2:
        raise ValueError(f"render_irradiance must return an (H, W) array, got shape {first.shape}")
    shape = first.shape
    H, W = shape
    if H > 65536 or W > 65536:
        raise ValueError(f"image {W}x{H} too large for uint16 coordinates")
    eps = float(params.log_eps)

    # Per-pixel state. float32 for the full-image arrays keeps each render step's own work small.
    L_prev = np.empty(shape, np.float32)
    _log_irradiance(first, eps, L_prev)
    if not np.isfinite(L_prev).all():
        raise ValueError(f"render_irradiance({t_start}) gave irradiance that is not finite or below -log_eps")
    L_new = np.empty_like(L_prev)
    # ESIM reference level per pixel (float64: it accumulates many +-C steps), plus the float32 levels
    # ref + C+ and ref - C- that the per-step full-image test compares against.
    ref64 = L_prev.reshape(-1).astype(np.float64)
    last_event_t = np.full(H * W, -np.inf, np.float64)

    z = rng.standard_normal((2, H, W), dtype=np.float32)
    c_pos = np.maximum(
        np.float32(params.contrast_pos) + np.float32(params.contrast_mismatch) * z[0], _MIN_CONTRAST
    )
    c_neg = np.maximum(
        np.float32(params.contrast_neg) + np.float32(params.contrast_mismatch) * z[1], _MIN_CONTRAST
    )
    c_pos = c_pos.astype(np.float32)
    c_neg = c_neg.astype(np.float32)
    inv_pos = (1.0 / c_pos).astype(np.float32)
    neg_inv_neg = (-1.0 / c_neg).astype(np.float32)
    c_pos64 = c_pos.reshape(-1).astype(np.float64)
    neg_c_neg64 = -c_neg.reshape(-1).astype(np.float64)
    upper = (ref64.reshape(shape) + c_pos).astype(np.float32)
    lower = (ref64.reshape(shape) - c_neg).astype(np.float32)
    upper_f = upper.reshape(-1)
    lower_f = lower.reshape(-1)

    diff = np.empty_like(L_prev)
    tmp = np.empty_like(L_prev)
    ratio_map = np.empty_like(L_prev)
    skip_top = int(math.floor((1.0 - params.step_quantile) * H * W))  # pixels the step test may ignore
    m_up = np.empty(shape, bool)
    m_dn = np.empty(shape, bool)

    mf = float(params.max_fraction)
    min_step = float(params.min_step_s)
    max_step = float(params.max_step_s)
    refractory = float(params.refractory_s)

    chunks_idx: list[np.ndarray] = []
    chunks_t: list[np.ndarray] = []
    chunks_p: list[np.ndarray] = []
    num_renders = 1
    num_rejected = 0
    num_forced = 0
    num_dropped = 0
    max_seen = 0.0

    def emit(t0: float, t1: float) -> None:
        """Threshold crossings of the linear segment L_prev(t0) -> L_new(t1); updates ref and last times."""
        nonlocal num_dropped
        np.greater_equal(L_new, upper, out=m_up)
        np.less_equal(L_new, lower, out=m_dn)
        np.logical_or(m_up, m_dn, out=m_up)
        idx = np.flatnonzero(m_up)
        if idx.size == 0:
            return
        # Only the few active pixels are worked on from here, in float64 for exact-enough times.
        l0 = L_prev.reshape(-1)[idx].astype(np.float64)
        l1 = L_new.reshape(-1)[idx].astype(np.float64)
        r = ref64[idx]
        cp = c_pos64[idx]
        cn = neg_c_neg64[idx]
        d = l1 - r
        up = d > 0
        sc = np.where(up, cp, cn)  # signed threshold of each active pixel
        n = np.floor(d / sc)  # number of crossings, >= 0
        if n.min() < 1:  # the float64 recomputation may disagree with the float32 test at the last ulp
            keep = n >= 1
            idx, l0, l1, r, cp, cn = idx[keep], l0[keep], l1[keep], r[keep], cp[keep], cn[keep]
            up, sc, n = up[keep], sc[keep], n[keep]
            if idx.size == 0:
                return
        r_new = r + n * sc  # ESIM: the reference moves by one threshold per crossing, dropped or not
        ref64[idx] = r_new
        upper_f[idx] = r_new + cp
        lower_f[idx] = r_new + cn
        slope = l1 - l0
        if (slope * sc <= 0).any():  # rounding left a crossing without a proper slope: put it at t1
            slope = np.where(slope * sc > 0, slope, sc * 1e-30)
        s_per_log = (t1 - t0) / slope
        t_first = t0 + (r + sc - l0) * s_per_log  # time the first level, r + sc, is reached
        t_gap = sc * s_per_log  # time between successive crossings of one pixel, > 0
        pol = np.where(up, np.int8(1), np.int8(-1))
        last = last_event_t[idx]
        n_max = int(n.max())
        for k in range(n_max):  # k = 0 .. n_max-1; n_max is 1 whenever max_fraction <= 1
            if k == 0:
                sel = None
                tk = t_first.copy() if n_max > 1 else t_first  # clipped in place below
            else:
                sel = np.flatnonzero(n > k)
                tk = t_first[sel] + k * t_gap[sel]
            np.minimum(tk, t1, out=tk)
            np.maximum(tk, t0, out=tk)
            last_k = last if sel is None else last[sel]
            ok = tk - last_k >= refractory
            if ok.all():
                sel_ok = sel
                tk_ok = tk
            else:
                num_dropped += int(ok.size - np.count_nonzero(ok))
                sel_ok = np.flatnonzero(ok) if sel is None else sel[ok]
                tk_ok = tk[ok]
            if sel_ok is None:
                last = tk_ok.copy() if n_max > 1 else tk_ok
                chunks_idx.append(idx)
                chunks_p.append(pol)
            else:
                last[sel_ok] = tk_ok
                chunks_idx.append(idx[sel_ok])
                chunks_p.append(pol[sel_ok])
            chunks_t.append(tk_ok)
        last_event_t[idx] = last

    t = t_start
    dt = max_step  # a static start costs one render; a moving one is corrected by the first rejection
    with tqdm(
        total=t_end - t_start, unit="s", mininterval=5, disable=not progress, desc="simulating events"
    ) as bar:
        while t < t_end:
            rejected_here = False
            while True:
                t_next = t + dt
                if t_end - t_next < min_step:  # never overshoot t_end, and never leave a sliver behind
                    t_next = t_end
                h = t_next - t
                irr = render(t_next)
                num_renders += 1
                if irr.shape != shape:
                    raise ValueError(f"render_irradiance({t_next}) changed shape from {shape} to {irr.shape}")
                _log_irradiance(irr, eps, L_new)
                np.subtract(L_new, L_prev, out=diff)
                # |change| / threshold per pixel, in the threshold of the change's own sign
                np.multiply(diff, inv_pos, out=tmp)
                np.multiply(diff, neg_inv_neg, out=ratio_map)
                np.maximum(tmp, ratio_map, out=ratio_map)
                peak = float(ratio_map.max())
                if not math.isfinite(peak):  # np.max propagates NaN
                    raise ValueError(
                        f"render_irradiance({t_next}) gave irradiance that is not finite or below -log_eps"
                    )
                if skip_top:
                    flat_ratio = ratio_map.reshape(-1)
                    ratio = max(
                        float(np.partition(flat_ratio, flat_ratio.size - 1 - skip_top)[-1 - skip_top]), 0.0
                    )
                else:
                    ratio = max(peak, 0.0)
                if ratio <= mf or h <= min_step * (1 + 1e-9):
                    break
                num_rejected += 1
                rejected_here = True
                dt = max(min_step, h * _STEP_SAFETY * mf / ratio)

            if ratio > mf:
                num_forced += 1
            max_seen = max(max_seen, peak)
            emit(t, t_next)
            L_prev, L_new = L_new, L_prev
            bar.update(h)
            t = t_next

            growth = 1.0 if rejected_here else _MAX_GROWTH
            dt_pred = h * _STEP_SAFETY * mf / ratio if ratio > 0 else math.inf
            dt = min(max(min(dt_pred, growth * h), min_step), max_step)

    # Background activity: splitting one Poisson(r * H * W * T) count uniformly over pixels is the same
    # as H * W independent per-pixel Poisson processes, and costs three draws instead of H * W.
    duration = t_end - t_start
    n_noise = int(rng.poisson(params.noise_rate_hz * H * W * duration)) if duration > 0 else 0
    if n_noise:
        chunks_idx.append(rng.integers(0, H * W, n_noise))
        chunks_t.append(np.sort(t_start + rng.random(n_noise) * duration))  # one sorted run for the merge
        chunks_p.append((rng.integers(0, 2, n_noise) * 2 - 1).astype(np.int8))

    if chunks_idx:
        flat = np.concatenate(chunks_idx)
        ts = np.concatenate(chunks_t)
        ps = np.concatenate(chunks_p)
        order = _order_by_time_then_pixel(ts, flat)
        ys, xs = np.divmod(flat[order], W)
        events = EventBatch(
            x=xs.astype(np.uint16), y=ys.astype(np.uint16), t=ts[order], p=ps[order].astype(np.int8)
        )
    else:
        events = EventBatch.empty()

    stats = SimulationStats(
        num_renders=num_renders,
        num_rejected_steps=num_rejected,
        num_events=len(events),
        num_noise_events=n_noise,
        max_step_fraction_seen=max_seen,
        events_per_second=len(events) / duration if duration > 0 else 0.0,
        num_forced_steps=num_forced,
        num_refractory_dropped=num_dropped,
        render_time_s=render_time,
        wall_time_s=time.perf_counter() - wall0,
    )
    return events, stats
