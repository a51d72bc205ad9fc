"""The fast rendering paths give exactly what the plain ones give: bands = one pass, cached rays = fresh rays."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.simulation import render
from aimmcal.simulation.ir_hall import BOARD
from aimmcal.simulation.render import ImageEffects, finish_image, ray_field, render_planar
from aimmcal.simulation.vision import SimulatedCell
from aimmcal.transforms import from_xyz_euler, translation
from aimmcal.vision.camera import Camera, _max_normalized_radius, normalized_rays
from aimmcal.vision.marker import RingMarker

SMALL = Camera.from_intrinsics(fx=400.0, cx=151.0, cy=97.5, width=300, height=200, dist=[-0.1, 0.04, 0.001, -0.002, 0.0])


def test_ray_field_equals_normalized_rays(rng):
    render._RAY_FIELDS.clear()
    for _ in range(6):  # overlapping windows: later ones come partly from tiles kept by earlier ones
        u0, v0 = int(rng.integers(-1, 250)), int(rng.integers(-1, 150))
        u1, v1 = int(rng.integers(u0 + 1, 302)), int(rng.integers(v0 + 1, 202))
        PU, PV = np.meshgrid(np.arange(u0, u1, dtype=float), np.arange(v0, v1, dtype=float))
        direct = normalized_rays(SMALL, np.stack([PU, PV], axis=-1))[..., :2].astype(np.float32)
        np.testing.assert_array_equal(ray_field(SMALL, u0, u1, v0, v1), direct)
    whole = ray_field(SMALL, -1, 301, -1, 201)
    assert whole.shape == (202, 302, 2) and np.isfinite(whole).all()
    other = Camera.from_intrinsics(fx=401.0, cx=151.0, cy=97.5, width=300, height=200)  # other intrinsics, own field
    assert not np.array_equal(ray_field(other, 0, 10, 0, 10), whole[1:11, 1:11])
    with pytest.raises(DataError, match=r"ray field \[-2, 5\)"):
        ray_field(SMALL, -2, 5, 0, 5)


def test_ray_field_keeps_few_cameras():
    render._RAY_FIELDS.clear()
    for k in range(render.RAY_FIELD_CAMERAS + 2):
        ray_field(Camera.from_intrinsics(fx=300.0 + k, width=64, height=48), 0, 8, 0, 8)
    assert len(render._RAY_FIELDS) == render.RAY_FIELD_CAMERAS


@pytest.mark.parametrize("supersample", [1, 2, 3])
def test_bands_give_the_one_pass_image(monkeypatch, rng, supersample):
    T_marker = from_xyz_euler([15.0, -8.0, 220.0], [0.3, -0.2, 0.7])
    T_board = from_xyz_euler([-300.0, -200.0, 2500.0], [np.pi + 0.2, 0.1, 0.3])
    cases = [
        (SMALL, T_marker, RingMarker().target(), None),
        (SMALL, T_board, BOARD.target(), None),
        (SMALL, T_board, BOARD.target(), rng.uniform(0, 1, (200, 300))),
    ]
    for cam, T, target, under in cases:
        banded = render_planar(cam, T, target, supersample=supersample, image=under)
        monkeypatch.setattr(render, "RENDER_BAND_SAMPLES", 1 << 40)  # one band: the whole region at once
        render._RAY_FIELDS.clear()
        whole = render_planar(cam, T, target, supersample=supersample, image=under)
        monkeypatch.undo()
        np.testing.assert_array_equal(banded, whole)
        assert (banded != (0.05 if under is None else under)).sum() > 100  # the target is in the image


@pytest.mark.parametrize("supersample", [2, 3])
def test_edge_supersampling_gives_every_sample_image(monkeypatch, rng, supersample):
    """Supersampling only near edges = every pixel supersampled (a given background image takes that pass)."""
    monkeypatch.setattr(render, "REMAP_COLS", 37)  # sample maps over several rows, a ragged last one
    marker, board = RingMarker().target(), BOARD.target()
    large = 0
    for k in range(12):
        ang = rng.uniform(-1.2, 1.2, 3)  # up to ~70° tilt: thin, oblique slivers too
        ang[2] = rng.uniform(-np.pi, np.pi)
        if k % 2:
            target, T = marker, from_xyz_euler([rng.uniform(-30, 30), rng.uniform(-20, 20), rng.uniform(150, 900)], ang)
        else:
            ang[0] += np.pi  # the board's printed face (-z) toward the camera
            T = from_xyz_euler([rng.uniform(-900, -300), rng.uniform(-600, -200), rng.uniform(2000, 9000)], ang)
            target = board
        evaluated = []

        def counting(x, y, shade=target.shade, evaluated=evaluated):
            evaluated.append(np.size(x))
            return shade(x, y)

        spy = render.PlanarTarget(shade=counting, extent=target.extent, back_value=target.back_value)
        fast = render_planar(SMALL, T, spy, background=0.1, supersample=supersample)
        n_fast = sum(evaluated)
        evaluated.clear()
        every = render_planar(SMALL, T, spy, background=0.1, supersample=supersample, image=np.full((200, 300), 0.1))
        np.testing.assert_array_equal(fast, every)
        if (every != 0.1).sum() > 2000 and evaluated:  # a large front view: most pixels in uniform patches
            large += 1
            assert n_fast < sum(evaluated)
    assert large >= 3


@pytest.mark.parametrize(("h", "sigma", "band_rows"), [(123, 1.1, 10), (331, 2.0, 7), (331, 0.6, 3), (64, 1.1, 64)])
def test_finish_image_bands_draw_the_noise_of_one_draw(monkeypatch, rng, h, sigma, band_rows):
    """Noise bands (and blocks of blurred rows, several with the kernel's margins) give the one-pass image."""
    img = rng.uniform(-0.1, 1.1, (h, 77))
    eff = ImageEffects(gain=0.7, offset=0.05, gradient=(1e-3, -2e-3), blur_sigma_px=sigma, noise_sigma=0.03)
    monkeypatch.setattr(render, "RENDER_BAND_SAMPLES", 77 * band_rows)  # e.g. 13 bands, the last one short
    r1 = np.random.default_rng(7)
    banded = finish_image(img, eff, r1)
    # the plain computation, written out
    r2 = np.random.default_rng(7)
    u, v = np.arange(77) - 38.0, np.arange(h) - (h - 1) / 2
    ref = (0.7 * img + 0.05) * (1.0 + 1e-3 * u[None, :] - 2e-3 * v[:, None])
    import cv2

    ref = cv2.GaussianBlur(ref, (0, 0), sigma) + r2.normal(0.0, 0.03, size=ref.shape)
    np.testing.assert_array_equal(banded, np.clip(np.rint(ref * 255.0), 0, 255).astype(np.uint8))
    assert r1.bit_generator.state == r2.bit_generator.state


def test_finish_image_blurs_only_rows_off_the_background(rng):
    """A uniform background outside some rows: the blur of those rows' band = the whole image's, bitwise."""
    import cv2

    used = 0
    for _ in range(60):
        h, w = int(rng.integers(30, 300)), int(rng.integers(20, 400))
        img = np.full((h, w), float(rng.choice([0.1, 0.15, rng.uniform()])))
        bh, bw = int(rng.integers(1, h // 4)), int(rng.integers(1, w // 2))
        r, c = int(rng.integers(0, h - bh + 1)), int(rng.integers(0, w - bw + 1))  # may touch the border
        img[r : r + bh, c : c + bw] = rng.choice([0.0, 1.0, rng.uniform()], size=(bh, bw))
        if rng.uniform() < 0.3:  # something in the first row, away from its first pixel
            img[0, int(rng.integers(1, w)) :] = 0.9
        eff = ImageEffects(
            gain=float(rng.uniform(0.5, 1.0)), offset=0.05, blur_sigma_px=float(rng.uniform(0.3, 4.0)), noise_sigma=0.02
        )
        box = render._blur_box(img, eff.blur_sigma_px)
        whole = cv2.GaussianBlur(eff.gain * img + eff.offset, (0, 0), eff.blur_sigma_px)
        if box is not None:
            used += 1
            _same_blur(render._blur_uniform_outside(img, box, eff), whole)
        seed = int(rng.integers(1 << 30))
        ref = np.clip(np.rint((whole + np.random.default_rng(seed).normal(0.0, 0.02, size=(h, w))) * 255.0), 0, 255)
        np.testing.assert_array_equal(finish_image(img, eff, np.random.default_rng(seed)), ref.astype(np.uint8))
    assert used >= 20
    assert render._blur_box(np.full((50, 60), 0.3), 1.2) == (0, 0)
    assert render._blur_box(rng.uniform(0, 1, (50, 60)), 1.2) is None  # nothing uniform: the whole image is blurred


def test_max_normalized_radius_is_cached_and_right():
    cam = SMALL.with_pose(translation([1.0, 2.0, 3.0]))
    w, h = cam.width, cam.height
    edge = np.array(
        [
            [0, 0],
            [w - 1, 0],
            [0, h - 1],
            [w - 1, h - 1],
            [(w - 1) / 2, 0],
            [0, (h - 1) / 2],
            [w - 1, (h - 1) / 2],
            [(w - 1) / 2, h - 1],
        ],
        dtype=float,
    )
    ref = np.hypot(*normalized_rays(cam, edge)[:, :2].T).max()
    assert cam.max_normalized_radius() == pytest.approx(ref, rel=1e-9)
    hits = _max_normalized_radius.cache_info().hits
    assert SMALL.max_normalized_radius() == cam.max_normalized_radius()  # the pose does not enter
    assert _max_normalized_radius.cache_info().hits == hits + 2


def test_render_cache_gives_the_same_images():
    T_tcp = from_xyz_euler([0.0, 0.0, 250.0], [0.1, 0.05, 0.2])
    base = dict(
        true_tcp=lambda q: translation([q[0], 0.0, 0.0]) @ T_tcp,
        T_world_station=np.eye(4),
        T_station_camera=np.eye(4),
        T_tcp_target=np.eye(4),
        T_target_marker=np.eye(4),
        camera=SMALL,
        marker=RingMarker(),
        in_range=lambda T: False,
        render=True,
    )
    plain, cached = SimulatedCell(**base), SimulatedCell(**base, render_cache={})
    r1, r2 = np.random.default_rng(3), np.random.default_rng(3)
    for q in ([0.0], [5.0], [0.0], [5.0]):  # the second image of each view comes from the cache
        np.testing.assert_array_equal(plain.image(np.array(q), r1), cached.image(np.array(q), r2))
    assert len(cached.render_cache) == 2
    assert np.ptp(plain.image(np.array([0.0]), r1)) > 200  # the marker's black and white are in the image


def test_rays_near_the_outline_only_give_the_image(monkeypatch, rng):
    """Rays and centre values only within NEAR_OUTLINE_PX of the projected outline: the image of every ray."""
    wide = Camera.from_intrinsics(fx=260.0, cx=149.0, cy=101.0, width=300, height=200, dist=[-0.3, 0.1, 0.002, -0.001, 0.0])
    cases = []
    for _ in range(12):
        T_board = from_xyz_euler(
            [rng.uniform(-600, 300), rng.uniform(-400, 200), rng.uniform(1500, 3500)],
            [np.pi + rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)],
        )
        T_marker = from_xyz_euler(
            [rng.uniform(-60, 60), rng.uniform(-40, 40), rng.uniform(120, 400)],
            [rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)],
        )
        cases += [(BOARD.target(), T_board), (RingMarker().target(), T_marker)]
    seen = 0
    for cam in (SMALL, wide):
        for target, T in cases:
            for s in (2, 3):
                render._RAY_FIELDS.clear()
                near = render_planar(cam, T, target, supersample=s)
                render._RAY_FIELDS.clear()
                monkeypatch.setattr(render, "_near_outline", lambda px, u0, v0, shape, margin: np.ones(shape, bool))
                every = render_planar(cam, T, target, supersample=s)
                monkeypatch.undo()
                np.testing.assert_array_equal(near, every)
                seen += (near != 0.05).sum() > 50
    assert seen > 40  # most targets are in the image


def _same_blur(part: np.ndarray, whole: np.ndarray) -> None:
    """Bitwise on this machine (measured: the runs' images are byte-identical); OpenCV's SIMD path for a
    crop may round differently on another CPU, so the test allows that rounding (1e-14 on values ~1)
    and no more."""
    np.testing.assert_allclose(part, whole, rtol=0.0, atol=1e-14)


def test_blur_of_the_aligned_columns_is_the_whole_images(rng):
    """Wide images, a patch anywhere: the blur of its aligned columns' part equals the whole image's, bitwise."""
    import cv2

    for _ in range(40):
        h, w = int(rng.integers(60, 240)), int(rng.choice([640, 1280, 1920, int(rng.integers(300, 2000))]))
        img = np.full((h, w), 0.15)
        bh, bw = int(rng.integers(1, h // 3)), int(rng.integers(1, w // 3))
        r, c = int(rng.integers(0, h - bh + 1)), int(rng.integers(0, w - bw + 1))
        img[r : r + bh, c : c + bw] = rng.uniform(0, 1, (bh, bw))
        eff = ImageEffects(gain=float(rng.uniform(0.5, 1.0)), offset=0.05, blur_sigma_px=float(rng.uniform(0.3, 3.0)))
        box = render._blur_box(img, eff.blur_sigma_px)
        assert box is not None
        _, _, (q0, q1), _ = render._blur_parts(img, box, eff)
        assert q1 - q0 < w or bw > w // 4  # the columns are cut where they can be
        whole = cv2.GaussianBlur(eff.gain * img + eff.offset, (0, 0), eff.blur_sigma_px)
        _same_blur(render._blur_uniform_outside(img, box, eff), whole)
