"""Synthetic camera views of known scenes: what the tests and the benchmark match.

Every image is ray cast, not warped: each pixel's ray (through the camera's intrinsics and
distortion, `cv2.undistortPoints`) meets the scene's surfaces, and the nearest hit is
shaded by a texture fixed to the surface. Two views of one scene therefore agree the way
two real cameras do, and the ground truth (depth, board pose) is known exactly.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass
class Camera:
    """A pinhole camera with OpenCV's distortion; `rotation`/`position` place it in the world
    (p_camera = rotationᵀ (p_world − position))."""

    K: np.ndarray
    size: tuple[int, int]  # width, height
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @staticmethod
    def ideal(f: float, size: tuple[int, int]) -> "Camera":
        w, h = size
        return Camera(np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]]), size)

    def rays(self, supersample: int = 1) -> np.ndarray:
        """World-frame ray directions (not normalised, z = 1 in the camera) for every
        sub-pixel sample: shape (h·s, w·s, 3)."""
        w, h = self.size
        s = supersample
        u = (np.arange(w * s) + 0.5) / s - 0.5
        v = (np.arange(h * s) + 0.5) / s - 0.5
        uu, vv = np.meshgrid(u, v)
        pix = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
        if np.any(self.D):
            crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-10)
            if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4
                norm = cv2.undistortPointsIter(pix, self.K, self.D, None, None, crit)
            else:  # OpenCV 5 takes the criteria in undistortPoints
                norm = cv2.undistortPoints(pix, self.K, self.D, criteria=crit)
        else:
            k = self.K
            norm = (pix - [k[0, 2], k[1, 2]]) / [k[0, 0], k[1, 1]]
        d = np.concatenate([norm.reshape(-1, 2), np.ones((norm.shape[0], 1))], axis=1)
        return (d @ self.rotation.T).reshape(h * s, w * s, 3)


def stereo_pair(f: float, size: tuple[int, int], baseline: float) -> tuple[Camera, Camera]:
    """A rectified pair: the right camera `baseline` m along the left camera's +x."""
    left = Camera.ideal(f, size)
    right = Camera.ideal(f, size)
    right.position = np.array([baseline, 0.0, 0.0])
    return left, right


# --- Textured scenes (stereo matching) --------------------------------------------------

class SolidTexture:
    """A grey-level texture fixed in the world: a sum of plane waves of random direction,
    phase and a wavelength of 6 to 60 mm: detail at the scales a 640-pixel matcher sees
    between 0.3 and 2 m, and none finer than a pixel there (finer waves would alias
    differently in the two views)."""

    def __init__(self, seed: int = 7, waves: int = 40, contrast: float = 50.0):
        self.contrast = contrast
        rng = np.random.default_rng(seed)
        dirs = rng.normal(size=(waves, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        freq = np.exp(rng.uniform(np.log(2 * np.pi / 0.06), np.log(2 * np.pi / 0.006), waves))
        self.k = dirs * freq[:, None]
        self.phase = rng.uniform(0, 2 * np.pi, waves)
        # Longer waves carry more contrast, as in natural images.
        self.amp = 1.0 / np.sqrt(freq / freq.min())

    def __call__(self, p: np.ndarray) -> np.ndarray:
        flat = p.reshape(-1, 3)
        acc = np.zeros(len(flat))
        for k, ph, a in zip(self.k, self.phase, self.amp):
            acc += a * np.sin(flat @ k + ph)
        acc /= np.sqrt(0.5 * np.sum(self.amp**2))
        return (128 + self.contrast * acc).reshape(p.shape[:-1])


@dataclass
class Sphere:
    center: np.ndarray
    radius: float


@dataclass
class Scene:
    """A textured plane z = `wall` (the still background, fronto-parallel to a camera at the
    origin looking along +z) and spheres in front of it."""

    wall: float = 2.0
    spheres: list[Sphere] = field(default_factory=list)
    texture: SolidTexture = field(default_factory=SolidTexture)

    def render(self, cam: Camera, noise: float = 0.0, rng: np.random.Generator | None = None,
               supersample: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """The camera's 8-bit grey image and its depth (camera z, m) per pixel."""
        d = cam.rays(supersample)
        o = cam.position
        t = np.full(d.shape[:2], np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            tw = (self.wall - o[2]) / d[..., 2]
        t = np.where(tw > 0, tw, t)
        for s in self.spheres:
            oc = o - s.center
            a = np.einsum("ijk,ijk->ij", d, d)
            b = 2 * d @ oc
            c = oc @ oc - s.radius**2
            disc = b * b - 4 * a * c
            ts = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.inf)
            t = np.where((ts > 0) & (ts < t), ts, t)
        p = o + d * t[..., None]
        grey = self.texture(p)
        depth_world = p - o
        z = depth_world @ cam.rotation[:, 2]
        s = supersample
        h, w = cam.size[1], cam.size[0]
        img = grey.reshape(h, s, w, s).mean(axis=(1, 3))
        depth = z.reshape(h, s, w, s)[:, s // 2, :, s // 2]
        if noise > 0:
            rng = rng or np.random.default_rng(0)
            img = img + rng.normal(0, noise, img.shape)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8), depth


# --- Boards (calibration and alignment) -------------------------------------------------

def checkerboard_texture(inner: tuple[int, int], px_per_square: int = 40,
                         margin_squares: float = 1.0) -> tuple[np.ndarray, float]:
    """A printable checkerboard with `inner` = (columns, rows) inner corners and a white
    margin; returns the image and the board coordinate (in squares) of its top-left pixel
    corner, negative by the margin."""
    cols, rows = inner[0] + 1, inner[1] + 1
    m = int(round(margin_squares * px_per_square))
    img = np.full((rows * px_per_square + 2 * m, cols * px_per_square + 2 * m), 255, np.uint8)
    for r in range(rows):
        for c in range(cols):
            if (r + c) % 2 == 0:
                y, x = m + r * px_per_square, m + c * px_per_square
                img[y:y + px_per_square, x:x + px_per_square] = 0
    return img, -margin_squares


def board_view(texture: np.ndarray, metres_per_px: float, origin_px: tuple[float, float],
               board_rotation: np.ndarray, board_position: np.ndarray, cam: Camera,
               supersample: int = 3, background: int = 90) -> np.ndarray:
    """The camera's view of a flat board printed with `texture`.

    The board's frame: x along the texture's columns, y along its rows, z into the board
    (OpenCV's board convention); `origin_px` is the texture pixel (x, y) at the board's
    origin. `board_rotation`/`board_position` place the board in the world
    (p_world = R p_board + t).
    """
    d = cam.rays(supersample)
    o = cam.position
    n = board_rotation[:, 2]
    denom = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((board_position - o) @ n) / denom
    p = o + d * t[..., None]
    local = (p - board_position) @ board_rotation  # board coordinates
    mx = (local[..., 0] / metres_per_px + origin_px[0]).astype(np.float32)
    my = (local[..., 1] / metres_per_px + origin_px[1]).astype(np.float32)
    behind = ~(t > 0)
    mx[behind] = -1e6
    big = cv2.remap(texture, mx - 0.5, my - 0.5, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=background)
    s = supersample
    h, w = cam.size[1], cam.size[0]
    return big.reshape(h, s, w, s).mean(axis=(1, 3)).round().astype(np.uint8)


def look_at(position: np.ndarray, target: np.ndarray, up=(0.0, -1.0, 0.0)) -> np.ndarray:
    """A camera rotation (columns: camera x, y, z in the world) looking from `position` at
    `target`, camera y (down) as close to `up`'s opposite as can be… i.e. image up = `-up`."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross(np.asarray(up, float), z)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)
