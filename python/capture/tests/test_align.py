"""Camera-to-tank alignment from a synthetic view of a ChArUco board at a known place."""
import math
from pathlib import Path
import tomllib

import cv2
import numpy as np
import pytest

from noctiluca_capture.align import (
    AlignError, CharucoSpec, TankCalibration, board_pose, camera_to_tank, degrees_xyz, rotation_xyz,
    write_scene)
from noctiluca_capture.cli import main
from noctiluca_capture.synthetic import Camera, board_view, look_at

SPEC = CharucoSpec()  # 7 × 5 squares of 5 cm, as `board` prints by default
PX = 100  # texture pixels per square


def angle_deg(a, b):
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(a.T @ b) - 1) / 2))))


def tank_view(camera_at, look, board_origin, board_rotation_deg, K=None, D=None):
    """A camera at `camera_at` in the tank (metres) looking at `look`, and its image of the
    board lying at `board_origin` with `board_rotation_deg`; the tank is the world."""
    K = K if K is not None else np.array([[620.0, 0, 318.0], [0, 620.0, 242.0], [0, 0, 1]])
    cam = Camera(K, (640, 480), D if D is not None else np.zeros(5), rotation=look_at(camera_at, look, up=(0, 1, 0)),
                 position=np.asarray(camera_at, float))
    tex = SPEC.image(PX)
    img = board_view(tex, SPEC.square / PX, (0.0, 0.0), rotation_xyz(board_rotation_deg),
                     np.asarray(board_origin, float), cam, background=150)
    return cam, img


@pytest.mark.parametrize("camera_at, look", [
    ((0.6, 1.3, 0.9), (0.55, 0.0, 0.2)),   # above and in front of the tank, looking down at 55°
    ((0.2, 1.0, -0.5), (0.5, 0.0, 0.3)),   # off to one side
    ((0.62, 1.5, 0.21), (0.6, 0.0, 0.2)),  # straight down
])
def test_a_board_view_recovers_the_tank_pose_within_a_centimetre_and_a_degree(camera_at, look):
    origin = (0.45, 0.0, 0.06)  # on the floor, face up (the default rotation 90, 0, 0)
    cam, img = tank_view(camera_at, look, origin, (90, 0, 0), D=np.array([-0.05, 0.01, 0, 0, 0]))
    pose = board_pose(img, cam.K, cam.D, SPEC)
    tank = camera_to_tank(pose, (90, 0, 0), origin)
    # The camera's optical centre and axes, as the calibration maps them into the tank.
    assert np.linalg.norm(tank.translation - cam.position) < 0.01, (tank.translation, cam.position)
    assert angle_deg(rotation_xyz(tank.rotation_deg), cam.rotation) < 1.0
    # And a point a metre in front of the camera lands where it is.
    ahead = tank.apply(np.array([[0.0, 0.0, 1.0]]))[0]
    assert np.linalg.norm(ahead - (cam.position + cam.rotation[:, 2])) < 0.01
    assert pose.rms_px < 0.5


def test_the_rotation_convention_is_about_x_then_y_then_z():
    # rotation_deg = [90, 0, 0] turns camera y (down) into tank z; [0, 0, 90] turns x into y.
    np.testing.assert_allclose(rotation_xyz([90, 0, 0]) @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(rotation_xyz([0, 0, 90]) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # x first, then y: (90, 90, 0) takes y to z (about x), then z to x (about y).
    np.testing.assert_allclose(rotation_xyz([90, 90, 0]) @ [0, 1, 0], [1, 0, 0], atol=1e-12)
    rng = np.random.default_rng(4)
    for deg in rng.uniform([-180, -89, -180], [180, 89, 180], (50, 3)):
        np.testing.assert_allclose(degrees_xyz(rotation_xyz(deg)), deg, atol=1e-9)
    # At ±90° about y, the angles are not unique, but the rotation is.
    r = rotation_xyz([30, 90, 20])
    np.testing.assert_allclose(rotation_xyz(degrees_xyz(r)), r, atol=1e-9)


def test_a_view_without_the_board_says_how_many_corners_it_found(tmp_path):
    blank = np.full((480, 640), 140, np.uint8)
    with pytest.raises(AlignError, match=r"blank.png: 0 ChArUco corner\(s\) of 24 found, at least 6 needed"):
        board_pose(blank, np.eye(3), np.zeros(5), SPEC, "blank.png")
    cv2.imwrite(str(tmp_path / "blank.png"), blank)
    assert main(["align", "--intrinsics", "600,600,320,240", "--image", str(tmp_path / "blank.png")]) == 2


SCENE = """name = "x"
effects = ["water", "stereo"]

[stereo]
service = "s"

[stereo.calibration]    # camera → tank
rotation_deg = [0.0, 0.0, 0.0]
translation = [0.0, 0.0, 0.0]
scale = 1.0

[glow]
shear = true
"""


def test_align_writes_the_scene_calibration_and_keeps_the_rest(tmp_path, capsys):
    cam, img = tank_view((0.6, 1.3, 0.9), (0.55, 0.0, 0.2), (0.45, 0.0, 0.06), (90, 0, 0))
    cv2.imwrite(str(tmp_path / "board.png"), img)
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE)
    k = cam.K
    code = main(["align", "--intrinsics", f"{k[0, 0]},{k[1, 1]},{k[0, 2]},{k[1, 2]}", "--image", str(tmp_path / "board.png"),
                 "--board-origin", "0.45,0,0.06", "--scene", str(scene)])
    assert code == 0, capsys.readouterr()
    doc = tomllib.loads(scene.read_text())
    c = doc["stereo"]["calibration"]
    assert np.linalg.norm(np.array(c["translation"]) - cam.position) < 0.01
    assert angle_deg(rotation_xyz(c["rotation_deg"]), cam.rotation) < 1.0
    assert doc["glow"] == {"shear": True} and doc["stereo"]["service"] == "s"
    assert (tmp_path / "scene.toml.bak").read_text() == SCENE
    assert scene.read_text().count("[stereo.calibration]") == 1


def test_write_scene_adds_or_replaces_a_sensor_table_and_refuses_what_it_cannot_edit(tmp_path):
    cal = TankCalibration(np.array([90.0, 0, 0]), np.array([0.6, 1.2, 0.2]))
    scene = tmp_path / "s.toml"
    scene.write_text("[stereo]\nservice = \"s\"\n\n[[stereo.sensor]]\nid = 1\nrotation_deg = [1, 2, 3]\n\n[glow]\n")
    assert "added a [[stereo.sensor]] of id 2" in write_scene(scene, cal, 2, "c")
    assert "replaced the [[stereo.sensor]] of id 1" in write_scene(scene, cal, 1, "c")
    sensors = tomllib.loads(scene.read_text())["stereo"]["sensor"]
    assert [s["id"] for s in sensors] == [1, 2]
    assert all(s["rotation_deg"] == [90.0, 0.0, 0.0] and s["translation"] == [0.6, 1.2, 0.2] for s in sensors)
    scene.write_text("[stereo]\ncalibration = { scale = 1.0 }\n")
    with pytest.raises(AlignError, match="written inline"):
        write_scene(scene, cal, None, "c")
    scene.write_text("[water]\n")
    with pytest.raises(AlignError, match="no \\[stereo\\] table"):
        write_scene(scene, cal, None, "c")
    scene.write_text("[stereo\n")
    with pytest.raises(AlignError, match="not valid TOML"):
        write_scene(scene, cal, None, "c")
    assert scene.read_text() == "[stereo\n", "a scene that cannot be edited is left as it was"


def test_with_a_stereo_calibration_the_board_is_found_in_the_rectified_left_camera(tmp_path, capsys):
    """The stereo source's points are in the rectified left camera (p_rect = R1 p_left):
    the calibration align writes maps that frame into the tank."""
    from noctiluca_capture.calibration import StereoCalibration

    K = np.array([[640.0, 0, 322.0], [0, 641.0, 236.0], [0, 0, 1]])
    D = np.array([-0.06, 0.015, 0.0004, -0.0002, 0.0])
    stereo = StereoCalibration.from_pair((640, 480), K, D, K, D, rotation_xyz([1.0, -6.0, 0.5]),
                                         np.array([-0.08, 0.002, 0.001]))
    assert angle_deg(stereo.R1, np.eye(3)) > 2, "a rectification that turns the left camera"
    cam, img = tank_view((0.6, 1.3, 0.9), (0.55, 0.0, 0.2), (0.45, 0.0, 0.06), (90, 0, 0), K=K, D=D)
    cv2.imwrite(str(tmp_path / "left.png"), img)
    stereo.save(tmp_path / "stereo.json")
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE)
    assert main(["align", "--calibration", str(tmp_path / "stereo.json"), "--image", str(tmp_path / "left.png"),
                 "--board-origin", "0.45,0,0.06", "--scene", str(scene)]) == 0, capsys.readouterr()
    c = tomllib.loads(scene.read_text())["stereo"]["calibration"]
    # Rectification turns the camera about its optical centre: the centre stays put.
    assert np.linalg.norm(np.array(c["translation"]) - cam.position) < 0.01
    assert angle_deg(rotation_xyz(c["rotation_deg"]), cam.rotation @ stereo.R1.T) < 1.0


@pytest.mark.parametrize("source", ["--device", "--side-by-side"])
def test_align_takes_its_image_from_a_camera(tmp_path, capsys, source):
    """A camera (here a recording of one: the same code path past the open) gives the board's
    image: its fifth frame, and the left half of a side-by-side frame."""
    cam, img = tank_view((0.6, 1.3, 0.9), (0.55, 0.0, 0.2), (0.45, 0.0, 0.06), (90, 0, 0))
    frame = img if source == "--device" else np.hstack([img, np.zeros_like(img)])
    video = tmp_path / "camera.mkv"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 30, frame.shape[::-1], False)
    for _ in range(6):
        w.write(frame)
    w.release()
    k = cam.K
    code = main(["align", "--intrinsics", f"{k[0, 0]},{k[1, 1]},{k[0, 2]},{k[1, 2]}", source, str(video),
                 "--board-origin", "0.45,0,0.06"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "board: 24 corners" in out, out
    at = out.split("camera: at [")[1].split("]")[0]
    assert np.linalg.norm(np.array([float(v) for v in at.split(",")]) - cam.position) < 0.01, out


def test_the_shipped_stereo_scene_takes_an_alignment_and_keeps_the_rest(tmp_path):
    shipped = Path(__file__).resolve().parents[3] / "scenes" / "stereo.toml"
    scene = tmp_path / "stereo.toml"
    scene.write_text(shipped.read_text())
    before = tomllib.loads(scene.read_text())
    cal = TankCalibration(np.array([100.0, -2.5, 1.0]), np.array([0.6, 1.25, 0.9]))
    assert "replaced [stereo.calibration]" in write_scene(scene, cal, None, "aligned")
    after = tomllib.loads(scene.read_text())
    assert after["stereo"]["calibration"] == {"rotation_deg": [100.0, -2.5, 1.0], "translation": [0.6, 1.25, 0.9],
                                              "scale": 1.0}
    after["stereo"].pop("calibration")
    before["stereo"].pop("calibration")
    assert after == before
