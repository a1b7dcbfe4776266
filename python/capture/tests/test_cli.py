"""The commands' answers to bad input: exit 2 and a line that says what and where."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from noctiluca_capture.calibration import StereoCalibration
from noctiluca_capture.cli import main


@pytest.fixture
def folder(tmp_path):
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        cv2.imwrite(str(tmp_path / side / "0.png"), np.zeros((200, 300), np.uint8))
    StereoCalibration.ideal(600, (640, 480), 0.1).save(tmp_path / "cal.json")
    return tmp_path


@pytest.mark.parametrize("args, message", [
    (["stereo", "--left", "/dev/video97", "--right", "/dev/video98", "--calibration", "{d}/cal.json"],
     "/dev/video97: no such device"),
    (["stereo", "--pairs", "{d}", "--calibration", "{d}/none.json"], "none.json: cannot read"),
    (["stereo", "--pairs", "{d}"], "--calibration FILE is needed"),
    (["stereo", "--synthetic", "--pairs", "{d}"], "give one source"),
    (["stereo", "--left", "/dev/video97", "--calibration", "{d}/cal.json"], "--left needs --right"),
    (["stereo", "--pairs", "{d}", "--calibration", "{d}/cal.json", "--domain", "clitest", "--seconds", "5"],
     "a 300×200 image, the calibration is for 640×480"),
    (["stereo", "--synthetic", "--size", "320x240", "--step", "5"], "step 5"),
    (["stereo", "--synthetic", "--min-depth", "0.01"], "more than half their width"),
    (["calibrate-stereo", "--pairs", "{d}", "--board", "9by6"], "expected inner corners as COLUMNSxROWS"),
    (["align", "--image", "{d}/left/0.png"], "--calibration FILE (a stereo pair) or --intrinsics"),
    (["align", "--intrinsics", "1,2,3", "--image", "{d}/left/0.png"], "expected 4 finite numbers"),
    (["align", "--calibration", "{d}/cal.json", "--image", "{d}/left/0.png"], "300×200, the calibration is for 640×480"),
    (["board", "--out", "{d}/nowhere/b.png"], "cannot write the image"),
])
def test_bad_input_exits_2_and_says_what(folder, capsys, args, message):
    assert main([a.format(d=folder) for a in args]) == 2
    assert message in capsys.readouterr().err
    for f in Path("/dev/shm").glob("iox2_clitest_*"):
        f.unlink(missing_ok=True)


def test_board_writes_a_printable_board_that_align_finds(tmp_path, capsys):
    assert main(["board", "--out", str(tmp_path / "b.png")]) == 0
    assert "7x5 ChArUco board of DICT_4X4_50; print it so that one square measures 50 mm" in capsys.readouterr().out
    img = cv2.imread(str(tmp_path / "b.png"), cv2.IMREAD_GRAYSCALE)
    # Seen square-on, as printed: every inner corner is found.
    code = main(["align", "--intrinsics", f"2000,2000,{img.shape[1] / 2},{img.shape[0] / 2}", "--image", str(tmp_path / "b.png")])
    assert code == 0
    assert "board: 24 corners" in capsys.readouterr().out


def _synthetic_views(frames=6, empty=3):
    from noctiluca_capture.sources import SyntheticPair
    return SyntheticPair(size=(320, 240), f=300.0, frames=frames, empty_frames=empty, fps=0)


def test_a_side_by_side_recording_is_split_into_the_two_views_and_ends_cleanly(tmp_path, capsys):
    from noctiluca_capture.sources import SideBySide
    src = _synthetic_views()
    video = tmp_path / "sbs.mkv"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 30, (640, 240), False)
    for a, b in src.views:
        w.write(np.hstack([a, b]))
    w.release()
    replay = SideBySide(str(video))
    for a, b in src.views:
        left, right, _ = replay.read()
        np.testing.assert_array_equal(left, a)
        np.testing.assert_array_equal(right, b)
    assert replay.read() is None, "a recording ends; a camera that stops is an error"
    StereoCalibration.ideal(300.0, (320, 240), 0.1).save(tmp_path / "cal.json")
    code = main(["stereo", "--side-by-side", str(video), "--calibration", str(tmp_path / "cal.json"),
                 "--learn-frames", "3", "--domain", "clitest", "--step", "1"])
    for f in Path("/dev/shm").glob("iox2_clitest_*"):
        f.unlink(missing_ok=True)
    assert code == 0
    # 9 frames: 3 to learn the wall, 6 with the ball sent.
    assert "stereo: 6 frames sent" in capsys.readouterr().err


def test_two_recorded_cameras_replay_as_a_pair(tmp_path):
    from noctiluca_capture.sources import TwoCameras
    src = _synthetic_views(frames=2, empty=1)
    for side, k in (("l", 0), ("r", 1)):
        w = cv2.VideoWriter(str(tmp_path / f"{side}.mkv"), cv2.VideoWriter_fourcc(*"FFV1"), 30, (320, 240), False)
        for v in src.views:
            w.write(v[k])
        w.release()
    pair = TwoCameras(str(tmp_path / "l.mkv"), str(tmp_path / "r.mkv"))
    for a, b in src.views:
        left, right, t = pair.read()
        np.testing.assert_array_equal(left, a)
        np.testing.assert_array_equal(right, b)
        assert t > 0
    assert pair.read() is None


def test_collect_keeps_the_pairs_where_both_cameras_see_the_board(tmp_path, capsys):
    from test_calibration import views
    pairs = views(count=3)
    for side in ("left", "right"):
        (tmp_path / "in" / side).mkdir(parents=True)
    blank = np.full((480, 640), 128, np.uint8)
    for k, (a, b) in enumerate([pairs[0], (blank, pairs[1][1]), pairs[1], pairs[2]]):
        cv2.imwrite(str(tmp_path / "in" / "left" / f"{k}.png"), a)
        cv2.imwrite(str(tmp_path / "in" / "right" / f"{k}.png"), b)
    code = main(["collect", "--pairs", str(tmp_path / "in"), "--board", "9x6", "--square", "0.03",
                 "--count", "3", "--every", "0", "--out", str(tmp_path / "out")])
    assert code == 0
    assert "3 pairs" in capsys.readouterr().out
    saved = sorted(p.name for p in (tmp_path / "out" / "left").iterdir())
    assert saved == ["000.png", "001.png", "002.png"]
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "out" / "left" / "001.png"), 0), pairs[1][0])


def test_a_service_iceoryx2_refuses_exits_1_and_names_it(capsys):
    code = main(["stereo", "--synthetic", "--size", "64x48", "--step", "1", "--synthetic-frames", "1", "--learn-frames", "1",
                 "--service", "bad\x00name", "--domain", "clitest"])
    for f in Path("/dev/shm").glob("iox2_clitest_*"):
        f.unlink(missing_ok=True)
    assert code == 1
    assert "service 'bad\\x00name' in domain 'clitest': iceoryx2 refused it" in capsys.readouterr().err
