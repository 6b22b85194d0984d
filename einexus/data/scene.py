"""Rooms of textured axis-aligned boxes (floor, walls, boxes and panels), and exact ray casting into them."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from einexus.data.textures import TextureAtlas, build_atlas


@dataclass(frozen=True)
class Scene:
    """Surface 0 is the room, seen from inside; surfaces 1.. are solid boxes seen from outside."""

    lo: np.ndarray  # (S, 3) lower corners
    hi: np.ndarray  # (S, 3) upper corners
    texture: np.ndarray  # (S, 6) texture id per face
    scale: np.ndarray  # (S, 6) metres per texture tile
    offset: np.ndarray  # (S, 6, 2) texture offsets, in tiles
    shade: np.ndarray  # (S, 6) lighting factor per face
    atlas: TextureAtlas
    safe_lo: np.ndarray  # region the camera may fly in without entering a box
    safe_hi: np.ndarray


def random_scene(rng: np.random.Generator, kind: str = "indoor", num_boxes: int = 10) -> Scene:
    """A room with boxes on the floor and panels on the walls, leaving a box-free flight region."""
    size = np.array([6.0, 5.0, 3.0]) if kind == "indoor" else np.array([14.0, 10.0, 5.0])
    room_lo = np.array([-size[0] / 2, -size[1] / 2, 0.0])
    room_hi = np.array([size[0] / 2, size[1] / 2, size[2]])
    margin = 1.4 if kind == "indoor" else 3.0
    safe_lo = room_lo + np.array([margin, margin, 0.8])
    safe_hi = room_hi - np.array([margin, margin, 0.8])
    los, his = [room_lo], [room_hi]
    for k in range(num_boxes):
        if k % 3 == 2:  # a thin panel standing in front of a wall
            wall = int(rng.integers(4))
            axis, side = wall // 2, wall % 2
            other = 1 - axis
            width = rng.uniform(0.5, 1.5)
            centre = rng.uniform(room_lo[other] + width, room_hi[other] - width)
            gap = rng.uniform(0.1, 0.6)
            lo = np.zeros(3)
            hi = np.zeros(3)
            base = room_hi[axis] - gap if side else room_lo[axis] + gap
            lo[axis], hi[axis] = (base - 0.05, base) if side else (base, base + 0.05)
            lo[other], hi[other] = centre - width / 2, centre + width / 2
            lo[2] = rng.uniform(0.3, 1.2)
            hi[2] = lo[2] + rng.uniform(0.5, 1.4)
        else:  # a box on the floor, between the flight region and a wall
            dims = rng.uniform([0.3, 0.3, 0.3], [1.0, 1.0, 1.4])
            while True:
                centre = rng.uniform(room_lo[:2] + dims[:2] / 2 + 0.05, room_hi[:2] - dims[:2] / 2 - 0.05)
                outside_safe = np.any(
                    (centre + dims[:2] / 2 < safe_lo[:2] - 0.3) | (centre - dims[:2] / 2 > safe_hi[:2] + 0.3)
                )
                if outside_safe:
                    break
            lo = np.array([centre[0] - dims[0] / 2, centre[1] - dims[1] / 2, 0.0])
            hi = np.array([centre[0] + dims[0] / 2, centre[1] + dims[1] / 2, dims[2]])
        los.append(lo)
        his.append(hi)
    n = len(los)
    num_textures = 18
    light = np.array([0.3, -0.5, 0.8])
    light /= np.linalg.norm(light)
    normals = np.array([[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]], dtype=float)
    shade = np.empty((n, 6))
    for s in range(n):
        facing = -normals if s == 0 else normals  # the room is seen from inside
        shade[s] = 0.45 + 0.55 * np.clip(facing @ light, 0, None) + rng.uniform(-0.05, 0.05, 6)
    return Scene(
        lo=np.array(los),
        hi=np.array(his),
        texture=rng.integers(0, num_textures, (n, 6)),
        scale=rng.uniform(0.8, 2.0, (n, 6)) * (1.0 if kind == "indoor" else 2.5),  # metres per tile
        offset=rng.uniform(0, 1, (n, 6, 2)),
        shade=np.clip(shade, 0.2, 1.0),
        atlas=build_atlas(rng, num_textures),
        safe_lo=safe_lo,
        safe_hi=safe_hi,
    )


@numba.njit(parallel=True, cache=True)
def _trace(
    origin, dirs, lo, hi, texture, scale, offset, shade, atlas, tile, pad, with_texture
):  # pragma: no cover
    """Per ray: nearest hit of the room (from inside) or a box (from outside), then, if asked, its irradiance
    by bilinear texture sampling in full floating point (cv2.remap's 1/32-px steps would make the image
    change in jumps, which the event simulator's adaptive steps cannot resolve)."""
    n = dirs.shape[0]
    depth = np.empty(n, np.float64)
    value = np.zeros(n, np.float32)
    stride = tile + 2 * pad
    n_box = lo.shape[0]
    for r in numba.prange(n):
        d0 = dirs[r, 0]
        d1 = dirs[r, 1]
        d2 = dirs[r, 2]
        inv0 = 1.0 / d0 if d0 != 0.0 else np.inf
        inv1 = 1.0 / d1 if d1 != 0.0 else np.inf
        inv2 = 1.0 / d2 if d2 != 0.0 else np.inf
        # leave the room through the nearest wall
        best = np.inf
        best_s = 0
        best_f = 0
        t = ((hi[0, 0] if d0 > 0 else lo[0, 0]) - origin[0]) * inv0
        if d0 != 0.0 and t < best:
            best, best_f = t, 1 if d0 > 0 else 0
        t = ((hi[0, 1] if d1 > 0 else lo[0, 1]) - origin[1]) * inv1
        if d1 != 0.0 and t < best:
            best, best_f = t, 3 if d1 > 0 else 2
        t = ((hi[0, 2] if d2 > 0 else lo[0, 2]) - origin[2]) * inv2
        if d2 != 0.0 and t < best:
            best, best_f = t, 5 if d2 > 0 else 4
        for s in range(1, n_box):  # slab test against each box (inf/nan from d == 0 compare false)
            a0 = (lo[s, 0] - origin[0]) * inv0
            b0 = (hi[s, 0] - origin[0]) * inv0
            a1 = (lo[s, 1] - origin[1]) * inv1
            b1 = (hi[s, 1] - origin[1]) * inv1
            a2 = (lo[s, 2] - origin[2]) * inv2
            b2 = (hi[s, 2] - origin[2]) * inv2
            n0, f0 = min(a0, b0), max(a0, b0)
            n1, f1 = min(a1, b1), max(a1, b1)
            n2, f2 = min(a2, b2), max(a2, b2)
            t_enter = max(n0, n1, n2)
            t_exit = min(f0, f1, f2)
            if t_enter <= t_exit and 1e-6 < t_enter < best:
                best = t_enter
                best_s = s
                if t_enter == n0:
                    best_f = 1 if d0 < 0 else 0
                elif t_enter == n1:
                    best_f = 3 if d1 < 0 else 2
                else:
                    best_f = 5 if d2 < 0 else 4
        depth[r] = best
        if not with_texture:
            continue
        p0 = origin[0] + best * d0
        p1 = origin[1] + best * d1
        p2 = origin[2] + best * d2
        axis = best_f // 2  # the face's two tangent axes span its texture coordinates
        if axis == 0:
            u, v = p1, p2
        elif axis == 1:
            u, v = p0, p2
        else:
            u, v = p0, p1
        u = u / scale[best_s, best_f] + offset[best_s, best_f, 0]
        v = v / scale[best_s, best_f] + offset[best_s, best_f, 1]
        x = texture[best_s, best_f] * stride + pad + (u - np.floor(u)) * tile - 0.5
        y = pad + (v - np.floor(v)) * tile - 0.5
        x0 = int(np.floor(x))
        y0 = int(np.floor(y))
        fx = x - x0
        fy = y - y0
        top = atlas[y0, x0] * (1 - fx) + atlas[y0, x0 + 1] * fx
        bottom = atlas[y0 + 1, x0] * (1 - fx) + atlas[y0 + 1, x0 + 1] * fx
        value[r] = (top * (1 - fy) + bottom * fy) * shade[best_s, best_f]
    return depth, value


def trace_rays(
    scene: Scene, origin: np.ndarray, dirs: np.ndarray, with_texture: bool
) -> tuple[np.ndarray, ...]:
    """Exact nearest hit along each ray: the ray parameter and (if ``with_texture``) the linear irradiance."""
    atlas = scene.atlas
    return _trace(
        np.ascontiguousarray(origin, dtype=np.float64),
        np.ascontiguousarray(dirs, dtype=np.float64),
        scene.lo,
        scene.hi,
        scene.texture,
        scene.scale,
        scene.offset,
        scene.shade,
        atlas.image,
        atlas.tile,
        atlas.pad,
        with_texture,
    )
