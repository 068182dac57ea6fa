import numpy as np
import pytest

from onetwovla.vl.augment import AugmentConfig, GripperPose, augment, composite_gripper, fisheye, gripper_mask


def _grid(h=64, w=64):
    """A bright image with a dark horizontal line near the top and a textured border."""
    img = np.full((h, w, 3), 180, np.uint8)
    img[8, :] = 0
    img[:, :2] = 255
    img[:2, :] = 255
    return img


def test_fisheye_keeps_size_and_centre():
    img = np.random.default_rng(0).integers(0, 256, (64, 48, 3), dtype=np.uint8)
    out = fisheye(img, 0.4)
    assert out.shape == img.shape and out.dtype == np.uint8
    # barrel distortion leaves the optical centre where it is
    assert np.array_equal(fisheye(np.full((65, 65, 3), 7, np.uint8), 0.4)[32, 32], [7, 7, 7])


def test_fisheye_moves_the_border():
    img = _grid()
    out = fisheye(img, 0.4)
    # corners look beyond the source image: filled black, the white frame moves inward
    assert out[0, 0].tolist() == [0, 0, 0] and out[63, 63].tolist() == [0, 0, 0]
    assert img[0, 0].tolist() == [255, 255, 255]
    # a straight dark line bends towards the centre, more so away from the middle column
    line = np.full((64, 64, 3), 180, np.uint8)
    line[16, :] = 0
    bent = fisheye(line, 0.3, fill=255)
    row_c = int(np.argmin(bent[:, 32, 0]))
    row_e = int(np.argmin(bent[:, 10, 0]))
    assert 16 < row_c < row_e


def test_fisheye_identity_and_errors():
    img = _grid()
    assert np.array_equal(fisheye(img, 0.0), img)
    with pytest.raises(ValueError, match="uint8"):
        fisheye(img.astype(np.float32))
    with pytest.raises(ValueError, match="strength"):
        fisheye(img, -1.0)


@pytest.mark.parametrize(
    "center,width,angle", [((32.0, 40.0), 20.0, 0.0), ((20.5, 30.0), 16.0, 0.0), ((40.0, 30.0), 18.0, 0.3)]
)
def test_gripper_lands_where_asked(center, width, angle):
    img = np.full((64, 64, 3), 120, np.uint8)
    out, mask = composite_gripper(img, center, width, angle=angle)
    assert out.shape == img.shape
    ys, xs = np.nonzero(mask)
    # gripper frame: a along the fingers (0 at the fingertips), b across them
    ca, sa = np.cos(angle), np.sin(angle)
    dx, dy = xs + 0.5 - center[0], ys + 0.5 - center[1]
    a, b = -dx * sa + dy * ca, dx * ca + dy * sa
    tips = a < 2.0
    assert tips.any()
    assert abs(b[tips].mean()) < 1.0  # fingertips symmetric about the requested centre
    assert a.min() > -3.0 and a[tips].min() < 1.0  # they end at the requested point
    assert abs(b).max() <= width / 2 * 1.1 + 1.0
    # nothing outside the mask changed
    assert np.array_equal(out[~mask], img[~mask])


def test_gripper_brightness_matches_image():
    dark = np.full((64, 64, 3), 30, np.uint8)
    bright = np.full((64, 64, 3), 220, np.uint8)
    d, md = composite_gripper(dark, (32, 40), 20)
    b, mb = composite_gripper(bright, (32, 40), 20)
    assert np.array_equal(md, mb)
    assert d[md].mean() < b[mb].mean()
    assert d[md].mean() < 80 and b[mb].mean() > 120


def test_gripper_mask_off_image_and_errors():
    assert not gripper_mask((32, 32), GripperPose((500.0, 500.0), 10.0)).any()
    with pytest.raises(ValueError, match="width"):
        composite_gripper(np.zeros((8, 8, 3), np.uint8), (4, 4), 0)


def test_augment_probabilities_and_determinism():
    img = _grid()
    cfg = AugmentConfig(fisheye_prob=1.0, gripper_prob=1.0)
    a, info_a = augment(img, np.random.default_rng(3), cfg)
    b, info_b = augment(img, np.random.default_rng(3), cfg)
    assert np.array_equal(a, b) and info_a == info_b and set(info_a) == {"fisheye", "gripper"}
    none, info = augment(img, np.random.default_rng(3), AugmentConfig(fisheye_prob=0.0, gripper_prob=0.0))
    assert np.array_equal(none, img) and info == {}
    with pytest.raises(ValueError, match="fisheye_prob"):
        AugmentConfig(fisheye_prob=2.0)
