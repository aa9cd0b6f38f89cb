"""Capon range-angle maps: point target, two-target resolution vs Bartlett, crops, fast ==
reference, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from dsp_synth import at_angle, frame_cube, radial_velocity
from helpers import PROFILES, profile

from onboard_agent.dsp import CaponProcessor
from onboard_agent.dsp.geometry import front_positions, steering
from onboard_agent.dsp.reference import bartlett_power, covariance, reference_range_angle
from onboard_agent.sectors import SECTOR_NAMES


def test_point_target_peaks_at_its_range_and_angle() -> None:
    p = profile("40hz")
    proc = CaponProcessor(p)
    dr = p.front.range_resolution_m
    target = radial_velocity(at_angle(16 * dr, 22.0, amplitude=50.0), 0.3)
    res = proc.update(frame_cube(p.front, [target], 0, noise_std=2.0))
    assert res.valid and res.power is not None and res.power.dtype == np.float32
    r, a = np.unravel_index(np.argmax(res.power), res.power.shape)
    assert r == 16 and abs(res.angles_deg[a] - 22.0) <= 1.0
    assert res.ranges_m[r] == pytest.approx(16 * dr)


def test_capon_resolves_two_targets_that_bartlett_merges() -> None:
    p = profile("40hz")
    front = p.front
    dr = front.range_resolution_m
    rng_bin, angles = 20, (0.0, 9.0)
    targets = [  # same range, different radial speeds (uncorrelated over the loops)
        radial_velocity(at_angle(rng_bin * dr, angles[0], amplitude=40.0), -0.6),
        radial_velocity(at_angle(rng_bin * dr, angles[1], amplitude=40.0), 0.7),
    ]
    cube = frame_cube(front, targets, 0, noise_std=1.0)
    res = CaponProcessor(p).update(cube)
    assert res.power is not None
    grid = res.angles_deg
    capon = res.power[rng_bin]

    def peaks(x: np.ndarray) -> list[float]:
        idx = [i for i in range(1, x.size - 1) if x[i] > x[i - 1] and x[i] >= x[i + 1]]
        top = sorted(idx, key=lambda i: x[i])[-2:]
        return sorted(float(grid[i]) for i in top if x[i] > x.max() - 3.0)

    spec = np.fft.fft(cube * np.hanning(front.samples), axis=2)[:, :, rng_bin]
    a = steering(front_positions(front), grid)
    bartlett = np.log(bartlett_power(covariance(spec.T), a))
    got = peaks(capon)
    assert len(got) == 2 and all(abs(g - t) <= 1.5 for g, t in zip(got, angles, strict=True))
    between = capon[(grid > angles[0] + 2) & (grid < angles[1] - 2)].min()
    assert capon[np.abs(grid - angles[0]) <= 1].max() - between > np.log(2.0)  # > 3 dB dip
    assert len(peaks(bartlett)) == 1  # the 8-element delay-and-sum beam cannot split them


def test_sector_crops() -> None:
    p = profile("50hz")
    proc = CaponProcessor(p)
    res = proc.update(frame_cube(p.front, [at_angle(1.0, -30.0)], 0, noise_std=2.0))
    assert res.power is not None and len(res.crops) == len(SECTOR_NAMES) == 3
    left, center, right = (res.angles_deg[s] for s in proc.sectors)
    assert left[0] == -45 and left[-1] == -16 and left.size == 30
    assert center[0] == -15 and center[-1] == 15 and center.size == 31
    assert right[0] == 16 and right[-1] == 45 and right.size == 30
    for crop, cols in zip(res.crops, proc.sectors, strict=True):
        np.testing.assert_array_equal(crop, res.power[:, cols])
        assert crop.shape[0] == res.ranges_m.size
    dr = p.front.range_resolution_m
    assert res.ranges_m[-1] <= p.obstacle.max_range_m < res.ranges_m[-1] + dr
    # the target at -30 deg is brightest in the left crop
    assert res.crops[0].max() > max(res.crops[1].max(), res.crops[2].max())
    batch = proc.model_input(res)
    assert batch.shape == (3, res.ranges_m.size, 31) and batch.dtype == np.float32
    assert batch.min() >= 0.0 and batch.max() <= 1.0
    np.testing.assert_array_equal(batch[1], proc.normalise(res.crops[1]))
    np.testing.assert_array_equal(batch[0, :, 1:], proc.normalise(res.crops[0]))
    np.testing.assert_array_equal(batch[0, :, 0], batch[0, :, 1])  # outer edge repeated
    np.testing.assert_array_equal(batch[2, :, :30], proc.normalise(res.crops[2]))
    np.testing.assert_array_equal(batch[2, :, 30], batch[2, :, 29])


def test_a_mirrored_static_scene_gives_mirrored_model_input() -> None:
    """What the collision training's ``mirror`` relies on: the uniform line array maps the
    scene mirrored in azimuth to the map mirrored in angle, and the outer-side padding of the
    crops turns a mirrored left crop into the right crop. The fixed level: at this test's
    0.5-count noise (below the ADC's quantisation) the map's low quantile is the targets'
    sidelobes, not a noise floor, and the level shift would compare two different things."""
    p = profile("40hz")
    p = p.model_copy(update={"obstacle": p.obstacle.model_copy(update={"level": "fixed"})})
    proc = CaponProcessor(p)

    def batch(sign: float, seed: int) -> np.ndarray:
        scene = [at_angle(0.8, -30.0 * sign, amplitude=40.0),
                 at_angle(2.1, -8.0 * sign, amplitude=25.0),
                 at_angle(3.0, 27.0 * sign, amplitude=30.0)]
        cube = frame_cube(p.front, scene, 0, noise_std=0.5, rng=np.random.default_rng(seed))
        return proc.model_input(proc.update(cube))

    a, b = batch(1.0, 1), batch(-1.0, 2)
    for i, j in ((0, 2), (1, 1), (2, 0)):
        assert a[i].max() > 0.8  # each sector holds a target
        np.testing.assert_allclose(b[j], a[i][:, ::-1], atol=0.06)  # noise differs


@pytest.mark.parametrize("name", PROFILES)
def test_fast_equals_reference(name: str) -> None:
    p = profile(name)
    rng = np.random.default_rng(7)
    scat = [
        radial_velocity(at_angle(1.3, -20.0, amplitude=40.0), 0.5),
        radial_velocity(at_angle(0.6, 33.0, amplitude=25.0), -0.2),
        at_angle(0.02, 0.0, amplitude=500.0),
    ]
    proc = CaponProcessor(p)
    for f in range(3):
        cube = frame_cube(p.front, scat, f, noise_std=4.0, rng=rng)
        a, b = proc.update(cube), reference_range_angle(cube, p)
        assert a.valid and b.valid and a.power is not None and b.power is not None
        np.testing.assert_allclose(a.power, b.power, atol=2e-3)
        np.testing.assert_array_equal(a.ranges_m, b.ranges_m)
        for ca, cb in zip(a.crops, b.crops, strict=True):
            np.testing.assert_allclose(ca, cb, atol=2e-3)


@pytest.mark.filterwarnings("ignore:invalid value encountered")
@pytest.mark.parametrize(
    ("mutate", "gappy", "reason"),
    [
        (lambda c: c, True, "gappy"),
        (lambda c: c[:16], False, "16 loops, the profile allows 32"),
        (lambda c: c[:, :4], False, "4 channels, the profile needs 8"),
        (lambda c: np.zeros_like(c), False, "all samples are zero"),
        (lambda c: np.where(np.arange(64) == 5, np.nan, c).astype(np.complex64), False, "NaN"),
        (lambda c: c.astype(np.complex128), False, "dtype complex128"),
    ],
)
def test_bad_input(mutate, gappy: bool, reason: str) -> None:
    p = profile("40hz")
    cube = mutate(frame_cube(p.front, [at_angle(1.0, 0.0)], 0, noise_std=1.0))
    for res in (CaponProcessor(p).update(cube, gappy=gappy),
                reference_range_angle(cube, p, gappy=gappy)):
        assert not res.valid and res.power is None and reason in res.reason


@pytest.mark.filterwarnings("ignore:invalid value encountered")
@pytest.mark.filterwarnings("ignore:divide by zero")
def test_zero_loading_on_a_rank_deficient_covariance_is_skipped() -> None:
    p = profile("40hz")
    p = p.model_copy(update={"obstacle": p.obstacle.model_copy(update={"diagonal_loading": 0.0})})
    cube = frame_cube(p.front, [at_angle(1.0, 10.0)], 0)  # one static target, no noise: rank 1
    res = CaponProcessor(p).update(cube)
    assert not res.valid and ("singular" in res.reason or "not finite" in res.reason)
