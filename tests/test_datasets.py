"""The synthetic data sets: layout, determinism, documented ranges and coherence character.

Coherence is measured here with plain numpy (the paper's coefficient of variation over 16^3
blocks), independently of the tree code.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from tspvol import datasets
from tspvol.errors import ParameterError

# Small sizes that keep each data set's character, and the shapes they must give.
SMALL = {
    "shock_wave": (dict(nx=128, ny=32, nz=32, steps=8), (8, 32, 32, 128)),
    "shear_flow": (dict(n=32, steps=6), (6, 32, 32, 32)),
    "delta_wing": (dict(nx=34, ny=104, nz=25, steps=10), (10, 25, 104, 34)),
}
# The value ranges the docstrings state ("about"), with a little slack.
RANGES = {"shock_wave": (0.95, 3.85), "shear_flow": (0.35, 2.2), "delta_wing": (0.8, 1.95)}
BLOCK = 16


@pytest.fixture(scope="module")
def small():
    """Each data set at its small size, generated once for the module."""
    return {name: datasets.load(name, **kwargs) for name, (kwargs, _) in SMALL.items()}


# ----------------------------------------------------------------------------- numpy oracle
def blocks(shape, size=BLOCK):
    """Slices (z, y, x) of the blocks tiling a (nz, ny, nx) grid from the origin."""
    nz, ny, nx = shape
    return [
        (slice(z, z + size), slice(y, y + size), slice(x, x + size))
        for z in range(0, nz, size)
        for y in range(0, ny, size)
        for x in range(0, nx, size)
    ]


def spatial_cov(series, block, a, b):
    """Standard deviation over mean of all the block's voxels in steps [a, b]."""
    values = series[a : b + 1][(slice(None),) + block].astype(np.float64)
    return values.std() / abs(values.mean())


def temporal_cov(series, block, a, b):
    """Mean over the block's voxels of each voxel's std / |mean| over steps [a, b] (0/0 = 0)."""
    values = series[a : b + 1][(slice(None),) + block].astype(np.float64)
    spread, mean = values.std(axis=0), np.abs(values.mean(axis=0))
    ratio = np.divide(spread, mean, out=np.zeros_like(spread), where=spread > 0)
    return float(ratio.mean())


def fraction(values, predicate):
    return float(np.mean([predicate(v) for v in values]))


# ----------------------------------------------------------------------------- every data set
@pytest.mark.parametrize("name", sorted(SMALL))
def test_shape_dtype_and_layout(small, name):
    data = small[name]
    assert data.shape == SMALL[name][1]
    assert data.dtype == np.float32
    assert data.flags.c_contiguous


@pytest.mark.parametrize("name", sorted(SMALL))
def test_values_are_positive_finite_and_in_the_documented_range(small, name):
    data = small[name]
    low, high = RANGES[name]
    assert np.isfinite(data).all()
    assert data.min() > 0.0
    assert low <= data.min() and data.max() <= high


@pytest.mark.parametrize("name", sorted(SMALL))
def test_same_seed_gives_the_same_data(small, name):
    kwargs = SMALL[name][0]
    np.testing.assert_array_equal(datasets.load(name, **kwargs, seed=0), small[name])


@pytest.mark.parametrize("name", sorted(SMALL))
def test_another_seed_gives_other_data(small, name):
    other = datasets.load(name, **SMALL[name][0], seed=1)
    assert other.shape == small[name].shape
    assert not np.array_equal(other, small[name])


@pytest.mark.parametrize("name", sorted(SMALL))
def test_describe_states_analogue_range_and_character(name):
    text = datasets.describe(name)
    for heading in ("Physical analogue", "Values lie in", "Character"):
        assert heading in text


def test_registry_names_the_three_generators():
    assert datasets.DATASETS == {
        "shock_wave": datasets.shock_wave,
        "shear_flow": datasets.shear_flow,
        "delta_wing": datasets.delta_wing,
    }


@pytest.mark.parametrize(
    "name, kwargs, shape",
    [
        ("shock_wave", dict(nx=1, ny=1, nz=1, steps=1), (1, 1, 1, 1)),
        ("shock_wave", dict(nx=37, ny=5, nz=3, steps=2), (2, 3, 5, 37)),
        ("shear_flow", dict(n=1, steps=1), (1, 1, 1, 1)),
        ("shear_flow", dict(n=7, steps=3), (3, 7, 7, 7)),
        ("delta_wing", dict(nx=1, ny=1, nz=1, steps=1), (1, 1, 1, 1)),
        ("delta_wing", dict(nx=9, ny=2, nz=5, steps=3), (3, 5, 2, 9)),
    ],
)
def test_tiny_and_odd_sizes_still_give_valid_data(name, kwargs, shape):
    data = datasets.load(name, **kwargs)
    assert data.shape == shape and data.dtype == np.float32 and data.flags.c_contiguous
    assert np.isfinite(data).all() and data.min() > 0.0


# ----------------------------------------------------------------------------- validation
def test_unknown_name_lists_the_known_ones():
    with pytest.raises(ParameterError) as caught:
        datasets.load("smoke_ring")
    message = str(caught.value)
    assert "smoke_ring" in message
    for known in ("shock_wave", "shear_flow", "delta_wing"):
        assert known in message
    with pytest.raises(ParameterError):
        datasets.describe("smoke_ring")


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "8", None])
@pytest.mark.parametrize(
    "name, parameter",
    [
        ("shock_wave", "nx"),
        ("shock_wave", "ny"),
        ("shock_wave", "nz"),
        ("shock_wave", "steps"),
        ("shear_flow", "n"),
        ("shear_flow", "steps"),
        ("delta_wing", "nx"),
        ("delta_wing", "ny"),
        ("delta_wing", "nz"),
        ("delta_wing", "steps"),
    ],
)
def test_bad_size_is_refused_naming_the_parameter(name, parameter, bad):
    with pytest.raises(ParameterError, match=parameter):
        datasets.load(name, **{parameter: bad})


@pytest.mark.parametrize("name", sorted(SMALL))
def test_bad_seed_is_refused(name):
    with pytest.raises(ParameterError, match="seed"):
        datasets.load(name, steps=1, seed=-1)


def test_numpy_integers_are_accepted():
    data = datasets.shock_wave(nx=np.int64(16), ny=np.int32(4), nz=4, steps=np.int16(2))
    assert data.shape == (2, 4, 4, 16)


# ----------------------------------------------------------------------------- shock wave
SHOCK = SMALL["shock_wave"][0]


def documented_front(step, nx, steps):
    """x_front = nx * (0.06 + 0.84 * step / (steps - 1)), as the docstring states."""
    return nx * (0.06 + 0.84 * step / (steps - 1))


def test_front_position_follows_the_documented_formula():
    nx, steps = SHOCK["nx"], SHOCK["steps"]
    for step in range(steps):
        assert datasets.shock_front_position(step, nx, steps) == pytest.approx(
            documented_front(step, nx, steps)
        )
    assert datasets.shock_front_position(0, 100, 1) == pytest.approx(6.0)
    with pytest.raises(ParameterError, match="step"):
        datasets.shock_front_position(steps, nx, steps)


def test_fluid_ahead_of_the_front_never_changes(small):
    shock = small["shock_wave"]
    nx, steps = SHOCK["nx"], SHOCK["steps"]
    for step in range(1, steps):
        ahead = math.ceil(documented_front(step, nx, steps))
        assert np.array_equal(shock[step, :, :, ahead:], shock[step - 1, :, :, ahead:])
        assert np.array_equal(shock[step, :, :, ahead:], shock[0, :, :, ahead:])


def test_front_compresses_the_gas_it_has_passed(small):
    shock = small["shock_wave"]
    nx, steps = SHOCK["nx"], SHOCK["steps"]
    for step in range(1, steps):
        previous = documented_front(step - 1, nx, steps)
        front = documented_front(step, nx, steps)
        swept = slice(math.ceil(previous), math.floor(front) - 1)  # passed during this step
        # Shocked states are 1.9 (light gas) to 3.7 (heavy gas); unshocked ones 1.0 and 2.6.
        assert shock[step, :, :, swept].min() > 1.8
        assert shock[step, :, :, swept].mean() > 1.3 * shock[step - 1, :, :, swept].mean()
    # The shocked light gas at the left end is about 1.9.
    assert shock[-1, :, :, :8].mean() == pytest.approx(1.9, abs=0.05)


def test_bricks_ahead_of_the_front_have_zero_temporal_error(small):
    shock = small["shock_wave"]
    nx, steps = SHOCK["nx"], SHOCK["steps"]
    checked = 0
    for step in range(1, steps):
        front = documented_front(step, nx, steps)
        for block in blocks(shock.shape[1:]):
            if block[2].start >= front:
                assert temporal_cov(shock, block, 0, step) == 0.0
                checked += 1
    assert checked > 0


def test_uniform_regions_are_spatially_coherent_but_not_constant(small):
    shock = small["shock_wave"]
    full_section = (slice(None), slice(None))
    unshocked_heavy = full_section + (slice(96, 112),)  # far ahead of the front at step 0
    shocked_light = full_section + (slice(0, 16),)  # behind the front, left of the interface
    for step, block in ((0, unshocked_heavy), (SHOCK["steps"] - 1, shocked_light)):
        for sub in blocks(shock[step][block].shape):
            cov = spatial_cov(shock[step][block][None], sub, 0, 0)
            assert 0.0 < cov < 0.01


def test_shocked_region_varies_a_little_in_time(small):
    shock = small["shock_wave"]
    last = SHOCK["steps"] - 1
    for sub in blocks((32, 32, 16)):  # the shocked light gas, x in [0, 16)
        cov = temporal_cov(shock, sub, last - 1, last)
        assert 0.0 < cov < 0.01


def test_most_shock_blocks_are_reusable_from_one_step_to_the_next(small):
    shock = small["shock_wave"]
    steps = SHOCK["steps"]
    all_blocks = blocks(shock.shape[1:])
    reusable = [
        fraction(all_blocks, lambda block: temporal_cov(shock, block, step - 1, step) < 0.01)
        for step in range(1, steps)
    ]
    assert np.mean(reusable) >= 0.55
    assert min(reusable) >= 0.4
    # The front and the mixing interface do change: some block needs new data every step.
    assert max(reusable) < 1.0
    mixing = max(temporal_cov(shock, block, steps - 2, steps - 1) for block in all_blocks)
    assert mixing > 0.05


def test_default_shock_generation_time(capsys):
    start = time.perf_counter()
    shock = datasets.shock_wave()
    seconds = time.perf_counter() - start
    assert shock.shape == (30, 64, 64, 512)
    with capsys.disabled():
        print(f"\nshock_wave() default size generated in {seconds:.2f} s")


# ----------------------------------------------------------------------------- shear flow
def test_shear_flow_is_incoherent_in_space_and_time(small):
    shear = small["shear_flow"]
    steps = shear.shape[0]
    all_blocks = blocks(shear.shape[1:])
    for step in range(steps):
        assert fraction(all_blocks, lambda b: spatial_cov(shear, b, step, step) > 0.1) >= 0.75
    for step in range(1, steps):
        changing = fraction(all_blocks, lambda b: temporal_cov(shear, b, step - 1, step) > 0.05)
        assert changing >= 0.75
    assert fraction(all_blocks, lambda b: temporal_cov(shear, b, 0, steps - 1) > 0.05) >= 0.75


def test_shear_layer_separates_a_slow_and_a_fast_stream(small):
    shear = small["shear_flow"]
    n = shear.shape[1]
    slow, fast = shear[:, :, : n // 8].mean(), shear[:, :, -(n // 8) :].mean()
    assert slow < 0.9 and fast > 1.3


# ----------------------------------------------------------------------------- delta wing
def test_delta_wing_is_coherent_in_space_and_time(small):
    wing = small["delta_wing"]
    steps = wing.shape[0]
    all_blocks = blocks(wing.shape[1:])
    assert fraction(all_blocks, lambda b: spatial_cov(wing, b, 0, 0) < 0.02) >= 0.6
    assert fraction(all_blocks, lambda b: temporal_cov(wing, b, 0, steps - 1) < 0.001) >= 0.6
    # The vortex varies slowly: no block changes by much from one step to the next.
    for step in range(1, steps):
        assert all(temporal_cov(wing, b, step - 1, step) < 0.005 for b in all_blocks)


def test_delta_wing_vortex_is_localised_and_moves(small):
    wing = small["delta_wing"]
    steps = wing.shape[0]
    all_blocks = blocks(wing.shape[1:])
    spatial = [spatial_cov(wing, b, 0, 0) for b in all_blocks]
    temporal = [temporal_cov(wing, b, 0, steps - 1) for b in all_blocks]
    assert max(spatial) > 0.05  # the core stands out from the background
    assert max(temporal) > 0.001  # and precesses and grows over the series
    assert wing.max() > 1.5 and np.median(wing) < 1.1
