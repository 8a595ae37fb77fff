"""The NumPy/Pillow photometric transforms keep the distribution of the albumentations ones they replace.

Reference figures (OLD_*) were measured on 2026-12-16 with albumentations 2.0.8, before it was removed, by
`old_statistics()` below (RandomShadow(shadow_roi=(0, 0, 1, 1), num_shadows_limit=(1, 1), shadow_dimension=4,
shadow_intensity_range=(0.3, 0.6), p=0.5) and RandomBrightnessContrast(brightness_limit=(-0.3, 0.2),
contrast_limit=(-0.1, 0.1), p=0.5), each in A.Compose(seed=7)), on N=4000 draws of a uniform grey (128) 80x160
RGB frame. The test `test_reference_figures_reproduce` reruns that measurement wherever albumentations is present.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.data.augmentation import Augmenter, add_shadow, adjust_brightness, translate

N = 4000
GREY = 128
#: shadow: P(shadow), mean area fraction | shadow, area quartiles | shadow, mean darkened/original ratio.
OLD_SHADOW = {"p": 0.50925, "area_mean": 0.11221, "area_q": (0.05367, 0.09242, 0.15055), "ratio_mean": 0.54666}
#: brightness: P(changed), mean of frame-mean / 128 | changed, its 10/50/90% quantiles.
OLD_BRIGHTNESS = {"p": 0.50325, "r_mean": 0.89191, "r_q": (0.49219, 0.88281, 1.29688)}


def shadow_statistics(frames: np.ndarray) -> dict:
    """Statistics of shadowed copies of a grey frame: how often, how large and how dark the shadow is."""
    area = (frames[..., 0] != GREY).mean(axis=(1, 2))
    has = area > 0
    ratio = np.array([f[f != GREY].mean() / GREY for f in frames[has]])
    return {"p": has.mean(), "area_mean": area[has].mean(), "area_q": tuple(np.quantile(area[has], [0.25, 0.5, 0.75])),
            "ratio_mean": ratio.mean()}


def brightness_statistics(frames: np.ndarray) -> dict:
    """Statistics of brightness/contrast-adjusted copies of a grey frame: how often and the mean-level ratio."""
    r = frames.astype(float).mean(axis=(1, 2, 3)) / GREY
    changed = (frames != GREY).any(axis=(1, 2, 3))
    return {"p": changed.mean(), "r_mean": r[changed].mean(), "r_q": tuple(np.quantile(r[changed], [0.1, 0.5, 0.9]))}


def grey() -> np.ndarray:
    return np.full((80, 160, 3), GREY, np.uint8)


def old_statistics() -> tuple[dict, dict]:
    """The measurement behind OLD_*: albumentations' transforms with the parameters the old Augmenter used."""
    import albumentations as A

    shadow = A.Compose([A.RandomShadow(shadow_roi=(0, 0, 1, 1), num_shadows_limit=(1, 1), shadow_dimension=4,
                                       shadow_intensity_range=(0.3, 0.6), p=0.5)], seed=7)
    bright = A.Compose([A.RandomBrightnessContrast(brightness_limit=(-0.3, 0.2), contrast_limit=(-0.1, 0.1), p=0.5)],
                       seed=7)
    img = grey()
    return (shadow_statistics(np.stack([shadow(image=img)["image"] for _ in range(N)])),
            brightness_statistics(np.stack([bright(image=img)["image"] for _ in range(N)])))


def assert_close(new: dict, old: dict, tol: dict) -> None:
    for key, ref in old.items():
        np.testing.assert_allclose(new[key], ref, atol=tol[key], err_msg=key)


def test_shadow_matches_old_distribution():
    rng = np.random.default_rng(0)
    img = grey()
    new = shadow_statistics(np.stack([add_shadow(img, rng) for _ in range(N)]))
    assert_close(new, OLD_SHADOW, {"p": 0.04, "area_mean": 0.01, "area_q": 0.01, "ratio_mean": 0.01})


def test_brightness_matches_old_distribution():
    rng = np.random.default_rng(0)
    img = grey()
    new = brightness_statistics(np.stack([adjust_brightness(img, rng) for _ in range(N)]))
    assert_close(new, OLD_BRIGHTNESS, {"p": 0.04, "r_mean": 0.03, "r_q": 0.04})


def test_reference_figures_reproduce():
    pytest.importorskip("albumentations")
    shadow, bright = old_statistics()
    assert_close(shadow, OLD_SHADOW, {"p": 1e-4, "area_mean": 1e-4, "area_q": 1e-4, "ratio_mean": 1e-4})
    assert_close(bright, OLD_BRIGHTNESS, {"p": 1e-4, "r_mean": 1e-4, "r_q": 1e-4})


@settings(max_examples=30, deadline=None)
@given(dx=st.floats(-30, 30), dy=st.floats(-5, 5), seed=st.integers(0, 2**16))
def test_translate_keeps_shape_and_range(dx, dy, seed):
    img = np.random.default_rng(seed).integers(0, 256, (20, 40, 3)).astype(np.uint8)
    out = translate(img, dx, dy)
    assert out.shape == img.shape and out.dtype == np.uint8
    if dx == 0 and dy == 0:
        assert np.array_equal(out, img)


def test_augmenter_is_deterministic_and_adjusts_steering():
    img = np.random.default_rng(1).integers(0, 256, (66, 200, 3)).astype(np.uint8)
    a, b = Augmenter(p=1.0, seed=3), Augmenter(p=1.0, seed=3)
    for _ in range(5):
        (ia, sa), (ib, sb) = a(img, 0.1), b(img, 0.1)
        assert np.array_equal(ia, ib) and sa == sb
        assert ia.shape == img.shape and ia.dtype == np.uint8
    untouched, s = Augmenter(p=0.0)(img, 0.1)
    assert untouched is img and s == 0.1


def test_geometric_only_augmentation_never_changes_a_uniform_frame_and_the_photometric_part_does():
    uniform = np.full((40, 80, 3), 120, dtype=np.uint8)  # flips and reflected shifts leave it as it is
    geometric = Augmenter(p=1.0, seed=3, photometric=False)
    assert all(np.array_equal(geometric(uniform)[0], uniform) for _ in range(50))
    paper = Augmenter(p=1.0, seed=3)
    assert any(not np.array_equal(paper(uniform)[0], uniform) for _ in range(50))


def test_a_monitor_trained_without_photometric_augmentation_keeps_the_setting_in_its_file(tmp_path):
    from selforacle.monitors import load_monitor, make

    frames = np.random.default_rng(0).integers(0, 255, (24, 160, 320, 3), dtype=np.uint8)
    monitor = make("sae", epochs=1, samples_per_epoch=16, photometric_augment=False)
    monitor.fit(np.stack([monitor.preprocess(f) for f in frames]))
    monitor.save(tmp_path / "m.pt")
    assert load_monitor(tmp_path / "m.pt").photometric_augment is False
