"""Camera-to-tank alignment from a printed ChArUco board at a known place in the tank.

The board's pose in the camera, p_camera = R_cb p_board + t_cb, comes from its detected
corners (`cv2.aruco.CharucoDetector`, then `cv2.solvePnP`). Where the board lies in the
tank is given: p_tank = R_tb p_board + t_tb. Eliminating p_board,

    p_tank = R_tb R_cbᵀ p_camera + (t_tb − R_tb R_cbᵀ t_cb),

which is the scene's `[stereo.calibration]` p_tank = R(scale · p_camera) + translation with
R = R_tb R_cbᵀ, scale 1 (the board's squares are given in metres, as the contract's points
are) and translation = t_tb − R t_cb. The scene writes R as `rotation_deg` [x, y, z]: about
x, then y, then z, R = R_z R_y R_x (`Calibration::from_degrees`, glam's EulerRot::ZYX).

The board's frame is OpenCV's: origin at its top-left chessboard corner as printed, x along
its columns, y down its rows, z into the board.
"""
from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

MIN_CORNERS = 6


class AlignError(Exception):
    """The board was not found well enough, or the scene cannot be written: says which."""


def rotation_xyz(deg) -> np.ndarray:
    """R = R_z R_y R_x of angles in degrees [x, y, z] (the scene's `rotation_deg`)."""
    x, y, z = (math.radians(float(a)) for a in deg)
    cx, sx, cy, sy, cz, sz = math.cos(x), math.sin(x), math.cos(y), math.sin(y), math.cos(z), math.sin(z)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def degrees_xyz(r: np.ndarray) -> np.ndarray:
    """The inverse of `rotation_xyz`: [x, y, z] in degrees, y in [−90, 90]."""
    sy = -r[2, 0]
    y = math.asin(max(-1.0, min(1.0, sy)))
    if abs(sy) < 1 - 1e-9:
        x = math.atan2(r[2, 1], r[2, 2])
        z = math.atan2(r[1, 0], r[0, 0])
    else:  # gimbal lock: x and z turn about the same axis; put it all in x
        z = 0.0
        x = math.atan2(-r[1, 2], r[1, 1])
    return np.degrees([x, y, z])


DICTIONARIES = {n: getattr(cv2.aruco, n) for n in dir(cv2.aruco) if re.fullmatch(r"DICT_(\d+X\d+_\d+|ARUCO_ORIGINAL|APRILTAG_\w+)", n)}


@dataclass
class CharucoSpec:
    # The default fills an A3 sheet (35 × 25 cm): large enough that a 640-pixel camera 1.5 m
    # away sees every marker's bits.
    squares: tuple[int, int] = (7, 5)  # columns, rows of chessboard squares
    square: float = 0.05               # m, a square's edge as printed
    marker: float = 0.037              # m, a marker's edge as printed
    dictionary: str = "DICT_4X4_50"

    def board(self):
        if self.dictionary not in DICTIONARIES:
            raise AlignError(f"dictionary {self.dictionary!r}: one of {', '.join(sorted(DICTIONARIES)[:8])} …")
        if not (2 <= self.squares[0] <= 64 and 2 <= self.squares[1] <= 64):
            raise AlignError(f"squares {self.squares[0]}x{self.squares[1]}: 2…64 each way")
        if not (0 < self.marker < self.square <= 1):
            raise AlignError(f"marker {self.marker} m and square {self.square} m: need 0 < marker < square ≤ 1 m")
        d = cv2.aruco.getPredefinedDictionary(DICTIONARIES[self.dictionary])
        return cv2.aruco.CharucoBoard(self.squares, self.square, self.marker, d)

    def image(self, px_per_square: int = 200, margin_px: int = 0) -> np.ndarray:
        """The board as printed: print it at `square` m per square."""
        c, r = self.squares
        return self.board().generateImage((c * px_per_square + 2 * margin_px, r * px_per_square + 2 * margin_px),
                                          marginSize=margin_px, borderBits=1)


@dataclass
class BoardPose:
    rotation: np.ndarray  # R_cb: board → camera
    translation: np.ndarray  # t_cb, m
    corners: int
    rms_px: float


def board_pose(grey: np.ndarray, K: np.ndarray, D: np.ndarray, spec: CharucoSpec, where: str = "the image") -> BoardPose:
    """The board's pose in the camera from one grey image."""
    board = spec.board()
    detector = cv2.aruco.CharucoDetector(board)
    corners, ids, markers, _ = detector.detectBoard(grey)
    total = (spec.squares[0] - 1) * (spec.squares[1] - 1)
    n = 0 if ids is None else len(ids)
    if n < MIN_CORNERS:
        seen = 0 if markers is None else len(markers)
        raise AlignError(
            f"{where}: {n} ChArUco corner(s) of {total} found, at least {MIN_CORNERS} needed ({seen} marker(s) seen): "
            f"is the whole board in view and lit, and is it a {spec.squares[0]}x{spec.squares[1]} board of {spec.dictionary}?")
    # Refine the interpolated corners on the image itself, in a window a quarter of a
    # square wide (0.13 → 0.05 px on the synthetic views).
    pts = corners.reshape(-1, 2)
    gaps = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(len(pts)) * 1e9
    win = int(np.clip(np.median(gaps.min(axis=1)) / 4, 2, 6))
    corners = cv2.cornerSubPix(grey, corners.astype(np.float32), (win, win), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4))
    obj, img = board.matchImagePoints(corners, ids)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, D, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise AlignError(f"{where}: the board's pose could not be solved from {n} corners")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, D, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, D)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img.reshape(-1, 2)) ** 2, axis=1))))
    return BoardPose(cv2.Rodrigues(rvec)[0], tvec.reshape(3), n, rms)


@dataclass
class TankCalibration:
    """The scene's `[stereo.calibration]`: p_tank = R(scale · p_camera) + translation."""

    rotation_deg: np.ndarray
    translation: np.ndarray
    scale: float = 1.0

    def apply(self, p_camera: np.ndarray) -> np.ndarray:
        return (rotation_xyz(self.rotation_deg) @ (self.scale * np.asarray(p_camera, float)).T).T + self.translation

    def toml_lines(self) -> list[str]:
        f = lambda v: "[" + ", ".join(f"{x:.4f}" if abs(x) >= 1e-9 else "0.0" for x in v) + "]"
        return [f"rotation_deg = {f(self.rotation_deg)}", f"translation = {f(self.translation)}", f"scale = {self.scale}"]


def camera_to_tank(pose: BoardPose, board_rotation_deg, board_origin) -> TankCalibration:
    """The calibration from the board's pose in the camera and its place in the tank
    (rotation board → tank, `rotation_deg` convention; origin in tank metres)."""
    r_tb = rotation_xyz(board_rotation_deg)
    r = r_tb @ pose.rotation.T
    t = np.asarray(board_origin, float) - r @ pose.translation
    return TankCalibration(degrees_xyz(r), t)


def write_scene(scene: Path, cal: TankCalibration, sensor_id: int | None, comment: str) -> str:
    """Writes `[stereo.calibration]` (or the `[[stereo.sensor]]` of `sensor_id`) into the
    scene file, keeping everything else as it is; the old file is kept as SCENE.bak. Returns
    what was done."""
    try:
        text = scene.read_text()
    except OSError as e:
        raise AlignError(f"{scene}: cannot read: {e.strerror}")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise AlignError(f"{scene}: not valid TOML ({e}); `noctiluca check` says more")
    stereo = doc.get("stereo")
    if not isinstance(stereo, dict):
        raise AlignError(f"{scene}: no [stereo] table: the scene has no camera to align")
    lines = text.splitlines()
    header = re.compile(r"^\s*\[")
    body = ["# " + comment] + cal.toml_lines()

    def table_end(start: int) -> int:
        end = start + 1
        while end < len(lines) and not header.match(lines[end]):
            end += 1
        while end > start + 1 and not lines[end - 1].strip():
            end -= 1  # keep the blank lines before the next table
        return end

    if sensor_id is None:
        starts = [i for i, l in enumerate(lines) if re.match(r"^\s*\[\s*stereo\s*\.\s*calibration\s*\]", l)]
        if not starts and "calibration" in stereo:
            raise AlignError(f"{scene}: stereo.calibration is written inline; make it a [stereo.calibration] table")
        if starts:
            s = starts[0]
            lines[s + 1:table_end(s)] = body
            what = f"replaced [stereo.calibration] at line {s + 1}"
        else:
            lines += ["", "[stereo.calibration]    # camera → tank: p_tank = R(scale · p_camera) + translation"] + body
            what = "added [stereo.calibration]"
    else:
        starts = [i for i, l in enumerate(lines) if re.match(r"^\s*\[\[\s*stereo\s*\.\s*sensor\s*\]\]", l)]
        found = None
        for s in starts:
            for l in lines[s + 1:table_end(s)]:
                m = re.match(r"^\s*id\s*=\s*(\d+)", l)
                if m and int(m.group(1)) == sensor_id:
                    found = s
        if found is not None:
            lines[found + 1:table_end(found)] = [f"id = {sensor_id}"] + body
            what = f"replaced the [[stereo.sensor]] of id {sensor_id} at line {found + 1}"
        else:
            lines += ["", "[[stereo.sensor]]", f"id = {sensor_id}"] + body
            what = f"added a [[stereo.sensor]] of id {sensor_id}"
    new = "\n".join(lines) + "\n"
    try:
        tomllib.loads(new)
    except tomllib.TOMLDecodeError as e:
        raise AlignError(f"{scene}: the edited scene would not be valid TOML ({e}); nothing written")
    backup = scene.with_name(scene.name + ".bak")
    tmp = scene.with_name(scene.name + ".tmp")
    try:
        backup.write_text(text)
        tmp.write_text(new)
        tmp.replace(scene)
    except OSError as e:
        raise AlignError(f"{scene}: cannot write: {e.strerror}")
    return f"{what}; the old scene is {backup.name}"
