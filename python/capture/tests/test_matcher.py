"""The real matcher (OpenCV SGBM) on synthetic rectified pairs of known depth."""
import numpy as np
import pytest

from noctiluca_capture.background import Background
from noctiluca_capture.calibration import StereoCalibration
from noctiluca_capture.matcher import MatchSettings, StereoMatcher
from noctiluca_capture.pipeline import StereoPipeline
from noctiluca_capture.synthetic import Scene, SolidTexture, Sphere, stereo_pair

F, SIZE, BASELINE = 600.0, (640, 480), 0.1


def render(scene, seed=0, noise=2.0):
    left, right = stereo_pair(F, SIZE, BASELINE)
    rng = np.random.default_rng(seed)
    a, depth = scene.render(left, noise, rng)
    b, _ = scene.render(right, noise, rng)
    return a, b, depth


def at(matcher, full):
    """A full-resolution truth map sampled at the matcher's pixels (their centres)."""
    s = matcher.step
    return full[s // 2::s, s // 2::s][: matcher.size[1], : matcher.size[0]]


@pytest.mark.parametrize("z", [0.5, 1.0, 1.5])
@pytest.mark.parametrize("step", [1, 2, 4])
def test_depth_is_within_two_percent_from_half_a_metre_to_one_and_a_half(z, step):
    ball = Sphere(np.array([0.05, -0.03, z]), 0.12 * z)
    a, b, truth = render(Scene(wall=2.0, spheres=[ball]), seed=int(z * 10) + step)
    m = StereoMatcher(StereoCalibration.ideal(F, SIZE, BASELINE), MatchSettings(), step)
    depth = m.depth(m.disparity(*m.rectify(a, b)))
    t = at(m, truth)
    on_ball = t < 1.9
    # Away from the outline, where a block straddles two depths.
    import cv2
    inner = cv2.erode(on_ball.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    err = np.abs(depth[inner] - t[inner]) / t[inner]
    found = np.isfinite(err)
    assert found.mean() > 0.9, f"only {found.mean():.0%} of the ball matched"
    assert np.median(err[found]) <= 0.02, f"median depth error {np.median(err[found]):.2%}"
    if step <= 2:
        assert np.percentile(err[found], 90) <= 0.02, f"90th percentile {np.percentile(err[found], 90):.2%}"


def test_points_lie_on_the_surface_they_were_matched_on():
    ball = Sphere(np.array([-0.1, 0.05, 0.9]), 0.1)
    a, b, _ = render(Scene(wall=2.0, spheres=[ball]), seed=3)
    m = StereoMatcher(StereoCalibration.ideal(F, SIZE, BASELINE), MatchSettings(), 2)
    lr, rr = m.rectify(a, b)
    pts = m.points(m.disparity(lr, rr), m.confidence(lr))
    near = pts[pts[:, 2] < 1.5]
    gap = np.abs(np.linalg.norm(near[:, :3] - ball.center, axis=1) - ball.radius)
    assert len(near) > 1000
    # x and y as well as z: the point is on the ball, within 1 % of its distance.
    assert np.median(gap) < 0.01 * 0.9, np.median(gap)
    assert np.all((near[:, 3] >= 0) & (near[:, 3] <= 1))


def test_a_surface_without_texture_gives_no_confident_points():
    flat = SolidTexture(contrast=0.0)  # a uniform grey wall
    a, b, _ = render(Scene(wall=1.0, texture=flat), noise=0.5)
    m = StereoMatcher(StereoCalibration.ideal(F, SIZE, BASELINE), MatchSettings(), 2)
    lr, rr = m.rectify(a, b)
    pts = m.points(m.disparity(lr, rr), m.confidence(lr))
    confident = pts[pts[:, 3] > 0.5]
    assert len(confident) < 0.01 * m.size[0] * m.size[1], len(confident)


def test_after_learning_the_background_only_what_is_in_front_of_it_is_sent():
    wall = Scene(wall=1.6)
    ball = Sphere(np.array([0.1, 0.0, 0.8]), 0.1)
    m = StereoMatcher(StereoCalibration.ideal(F, SIZE, BASELINE), MatchSettings(), 2)
    pipeline = StereoPipeline(m, Background(m.focal_baseline, learn_frames=4, fps=30))
    for k in range(4):
        a, b, _ = render(wall, seed=k)
        assert len(pipeline.process(a, b)) == 0, "nothing is sent while the background is learned"
    a, b, _ = render(wall, seed=10)
    still = pipeline.process(a, b)
    assert len(still) < 0.002 * m.size[0] * m.size[1], f"{len(still)} points of an unchanged view"
    a, b, truth = render(Scene(wall=1.6, spheres=[ball]), seed=11)
    pts = pipeline.process(a, b)
    on_ball = np.abs(np.linalg.norm(pts[:, :3] - ball.center, axis=1) - ball.radius) < 0.02
    assert on_ball.mean() > 0.97, f"{(~on_ball).sum()} of {len(pts)} points are not on the ball"
    ball_pixels = (at(m, truth) < 1.5).sum()
    assert len(pts) > 0.8 * ball_pixels, f"{len(pts)} points for {ball_pixels} ball pixels"


def test_what_stays_still_joins_the_background_after_the_absorb_time():
    m = StereoMatcher(StereoCalibration.ideal(F, SIZE, BASELINE), MatchSettings(), 4)
    bg = Background(m.focal_baseline, learn_frames=2, fps=10, absorb=0.5)  # 5 frames
    wall = Scene(wall=1.6)
    with_ball = Scene(wall=1.6, spheres=[Sphere(np.array([0.0, 0.0, 0.8]), 0.12)])
    for k in range(2):
        a, b, _ = render(wall, seed=k)
        bg.update(m.disparity(*m.rectify(a, b)))
    a, b, _ = render(with_ball, seed=5)
    d = m.disparity(*m.rectify(a, b))
    counts = [int(bg.update(d).sum()) for _ in range(7)]
    assert counts[0] > 200 and counts[3] > 200, counts
    assert counts[6] < 0.05 * counts[0], counts


@pytest.mark.parametrize("change, message", [
    (dict(step=5), "step 5"),
    (dict(settings=MatchSettings(min_depth=0.05)), "more than half their width"),
    (dict(settings=MatchSettings(block=4)), "block 4"),
    (dict(settings=MatchSettings(min_depth=2, max_depth=1)), "depth range"),
])
def test_settings_that_cannot_work_are_refused_with_what_is_wrong(change, message):
    args = dict(settings=MatchSettings(), step=1) | change
    with pytest.raises(ValueError, match=message):
        StereoMatcher(StereoCalibration.ideal(F, SIZE, BASELINE), args["settings"], args["step"])
