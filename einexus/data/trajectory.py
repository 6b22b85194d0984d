"""Smooth 6-DoF flights through a room, like MVSEC's indoor_flying: sums of slow sinusoids."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Flight:
    """Camera pose T_w_c as a smooth function of time (camera x right, y down, z forward; world z up)."""

    centre: np.ndarray  # (3,)
    amplitude: np.ndarray  # (2, 3) two harmonics per axis, metres
    frequency: np.ndarray  # (2, 3) Hz
    phase: np.ndarray  # (2, 3)
    yaw0: float
    yaw_rate: float  # rad/s, a slow pan around the room
    angle_amplitude: np.ndarray  # (3,) yaw, pitch, roll wobble, rad
    angle_frequency: np.ndarray  # (3,) Hz
    angle_phase: np.ndarray  # (3,)
    pitch0: float

    def position(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(t)[:, None, None]
        return self.centre + (self.amplitude * np.sin(2 * np.pi * self.frequency * t + self.phase)).sum(
            axis=1
        )

    def angles(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(t)[:, None]
        wobble = self.angle_amplitude * np.sin(2 * np.pi * self.angle_frequency * t + self.angle_phase)
        return wobble + np.array([self.yaw0, self.pitch0, 0.0]) + np.array([self.yaw_rate, 0.0, 0.0]) * t

    def pose(self, t: np.ndarray) -> np.ndarray:
        """(N, 4, 4) camera-to-world poses at times ``t`` (seconds from the flight's start)."""
        ang = self.angles(t)
        yaw, pitch, roll = ang[:, 0], ang[:, 1], ang[:, 2]
        forward = np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], axis=1)
        right0 = np.stack([np.sin(yaw), -np.cos(yaw), np.zeros_like(yaw)], axis=1)
        down0 = np.cross(forward, right0)
        c, s = np.cos(roll)[:, None], np.sin(roll)[:, None]
        right = c * right0 + s * down0
        down = -s * right0 + c * down0
        T = np.tile(np.eye(4), (len(yaw), 1, 1))
        T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = right, down, forward
        T[:, :3, 3] = self.position(t)
        return T


def random_flight(
    rng: np.random.Generator, safe_lo: np.ndarray, safe_hi: np.ndarray, speed: float, rotation_dps: float
) -> Flight:
    """A flight that stays inside [safe_lo, safe_hi], with peak speeds of about ``speed`` m/s and
    ``rotation_dps`` deg/s."""
    centre = (safe_lo + safe_hi) / 2
    half = (safe_hi - safe_lo) / 2
    frequency = rng.uniform(0.08, 0.25, (2, 3))
    # peak speed of a harmonic is 2*pi*f*A; split the budget between the harmonics and axes
    amplitude = speed / (2 * np.pi * frequency) / np.sqrt(6) * rng.uniform(0.7, 1.3, (2, 3))
    amplitude = np.minimum(amplitude, half / 2)
    rot = np.deg2rad(rotation_dps)
    angle_frequency = rng.uniform(0.1, 0.3, 3)
    angle_amplitude = rot / (2 * np.pi * angle_frequency) * np.array([0.6, 0.35, 0.2])
    return Flight(
        centre=centre,
        amplitude=amplitude,
        frequency=frequency,
        phase=rng.uniform(0, 2 * np.pi, (2, 3)),
        yaw0=float(rng.uniform(0, 2 * np.pi)),
        yaw_rate=float(rng.choice([-1, 1]) * rot * 0.4),
        angle_amplitude=np.minimum(angle_amplitude, np.deg2rad([40.0, 15.0, 8.0])),
        angle_frequency=angle_frequency,
        angle_phase=rng.uniform(0, 2 * np.pi, 3),
        pitch0=float(np.deg2rad(rng.uniform(-15, 0))),
    )
