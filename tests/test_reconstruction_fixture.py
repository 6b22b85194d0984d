"""Acceptance: FireNet with EVREAL's weights turns real DAVIS240C events (EC boxes_rotation) into an image.

The fixture has 30,000 events (13 ms) and no frames, so the recurrent run uses 20 windows of 1,500 events,
as EVREAL's ``k_events`` protocol would. Edges test: a reconstruction has intensity edges where the scene's
edges are, and the latest events mark them; so |Laplacian| averaged over the pixels that fired in the last
window must clearly exceed its average over the pixels that never fired. A random-init FireNet's output is
a faint, noisy function of all past events (measured: 1.59 to 2.12 over seeds 0-5, std 0.002-0.003), the
official one a recognisable scene of boxes and a checkerboard (5.08, std 0.054); the threshold 3 lies
between. The ratio over all pixels that fired (not only the last window's) does not separate them (1.5-1.7
for both), nor does the Sobel gradient.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from conftest import shared_file

from einexus.data.ec import read_events
from einexus.events import event_mask
from einexus.models.reconstruction import build_reconstructor, load_reconstructor
from einexus.reconstruct import array_events, reconstruct

torch.set_num_threads(1)
WIDTH, HEIGHT = 240, 180
WINDOWS = 20
EDGE_RATIO = 3.0
MIN_STD = 0.02  # about 5 grey levels: not a constant image


@pytest.fixture(scope="module")
def fixture_events():
    return read_events(shared_file("fixtures/ec_boxes_rotation/events.txt"), WIDTH, HEIGHT)


def last_frame_and_edge_ratio(model, events) -> tuple[np.ndarray, float]:
    bounds = np.linspace(0, len(events), WINDOWS + 1).astype(int)
    image_t = np.append(events.t[bounds[:-1]], events.t[-1] + 1e-6)  # the last window takes the last event
    frames, _ = reconstruct(
        model, array_events(events.x, events.y, events.t, events.p), image_t, HEIGHT, WIDTH, progress=False
    )
    last = frames[-1]
    fired_last = event_mask(events.x[bounds[-2] :], events.y[bounds[-2] :], HEIGHT, WIDTH)
    never = ~event_mask(events.x, events.y, HEIGHT, WIDTH)
    laplacian = np.abs(cv2.Laplacian(last, cv2.CV_32F))
    return last, float(laplacian[fired_last].mean() / laplacian[never].mean())


def test_official_firenet_reconstructs_the_real_events(fixture_events):
    model, source = load_reconstructor("firenet", shared_file("weights/firenet/model.pth"))
    assert source.startswith("official (EVREAL FireNet")
    last, ratio = last_frame_and_edge_ratio(model, fixture_events)
    print(f"official FireNet: edge ratio {ratio:.2f}, std {last.std():.3f}")
    assert np.isfinite(last).all()
    assert last.std() > MIN_STD
    assert ratio >= EDGE_RATIO


def test_random_firenet_fails_the_edge_test(fixture_events):
    torch.manual_seed(0)
    last, ratio = last_frame_and_edge_ratio(build_reconstructor("firenet"), fixture_events)
    print(f"random-init FireNet: edge ratio {ratio:.2f}, std {last.std():.3f}")
    assert ratio < EDGE_RATIO and last.std() < MIN_STD
