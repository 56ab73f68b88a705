"""Synthetic analogues of the three time series of Shen, Chiang and Ma (1999), Table 1.

Every generator returns a C-contiguous ``float32`` array of shape ``(T, nz, ny, nx)`` (x fastest),
strictly positive and finite, and the same array for the same arguments and seed.  The default
sizes are the paper's:

============  =====  ====================  ===================================================
name          steps  grid nx x ny x nz     character
============  =====  ====================  ===================================================
shock_wave    30     512 x 64 x 64         coherent except at the shock front and the mixing
                                           interface behind it
shear_flow    40     128 x 128 x 128       incoherent in space and in time
delta_wing    50     67 x 209 x 49         coherent in space and time away from a slowly
                                           precessing vortex
============  =====  ====================  ===================================================

Features are placed and sized in fractions of the domain, so a smaller grid keeps the
character.  ``describe(name)`` returns a generator's documentation and ``load(name, **kwargs)``
calls it by name.
"""

from __future__ import annotations

import inspect
import math

import numpy as np

from .errors import ParameterError

__all__ = [
    "DATASETS",
    "delta_wing",
    "describe",
    "load",
    "shear_flow",
    "shock_front_position",
    "shock_wave",
]


# ----------------------------------------------------------------------------- validation
def _check_count(name: str, value: object, minimum: int = 1) -> int:
    """An integer argument ``>= minimum``, as a Python int; bools are refused."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ParameterError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_seed(seed: object) -> int:
    return _check_count("seed", seed, minimum=0)


def _check_step(step: object, steps: int) -> int:
    step = _check_count("step", step, minimum=0)
    if step >= steps:
        raise ParameterError(f"step must be < steps ({steps}), got {step}")
    return step


# ----------------------------------------------------------------------------- shared tools
def _smoothstep(u: np.ndarray) -> np.ndarray:
    """0 for u <= 0, 1 for u >= 1, C1 in between: a transition with compact support, so that
    values outside it are exactly the end states (a tanh tail would touch every voxel)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, ...], sigma: float) -> np.ndarray:
    """Periodic Gaussian-filtered white noise with zero mean and unit standard deviation."""
    white = rng.standard_normal(shape, dtype=np.float32)
    axes = tuple(range(len(shape)))
    spectrum = np.fft.rfftn(white, axes=axes)
    frequencies = [np.fft.fftfreq(n) for n in shape[:-1]] + [np.fft.rfftfreq(shape[-1])]
    squared = np.zeros(spectrum.shape, dtype=np.float32)
    for axis, f in enumerate(frequencies):
        view = [1] * len(shape)
        view[axis] = f.size
        squared += (f.astype(np.float32) ** 2).reshape(view)
    # The Fourier transform of a Gaussian kernel of width sigma (in voxels).
    spectrum *= np.exp(np.float32(-2.0 * math.pi**2 * sigma**2) * squared)
    field = np.fft.irfftn(spectrum, s=shape, axes=axes).astype(np.float32, copy=False)
    field -= field.mean(dtype=np.float64)
    spread = float(field.std(dtype=np.float64))
    if spread == 0.0:  # a single voxel, or every mode filtered away
        return np.zeros(shape, dtype=np.float32)
    field /= np.float32(spread)
    return field


def _progress(step: int, steps: int) -> float:
    """Step as a fraction of the series, 0 at the first step and 1 at the last."""
    return step / (steps - 1) if steps > 1 else 0.0


# ----------------------------------------------------------------------------- shock wave
# Densities relative to the light gas: the heavy gas is 2.6 times denser, and a shock of
# Mach number about 1.5 compresses each gas by a factor of about 1.4 to 1.9.
LIGHT_GAS = 1.0
HEAVY_GAS = 2.6
LIGHT_GAS_SHOCKED = 1.9
HEAVY_GAS_SHOCKED = 3.7

# Lengths are fractions of nx; "progress" runs from 0 at the first step to 1 at the last.
_FRONT_START = 0.06
_FRONT_END = 0.90
_SHOCK_THICKNESS = 0.003
_INTERFACE_X = 0.22
_INTERFACE_THICKNESS = 0.004
_INTERFACE_AMPLITUDE = 0.02
_INTERFACE_GROWTH = 2.5  # relative growth of the perturbation per unit of progress
_INTERFACE_SPEED = 0.21  # a quarter of the shock speed: the interface lags behind the front
_MIXING_WIDTH = 0.016  # half-width of the mixing layer after a unit of progress (grows as sqrt)
_MIXING_STRENGTH = 0.6  # standard deviation of the mixed fraction at the layer's centre
# Relative amplitudes of the static ripple everywhere and of the sound behind the front:
# both keep the spatial and temporal coefficient of variation of a uniform brick below 0.01.
_STATIC_RIPPLE = 0.004
_ACOUSTIC_RIPPLE = 0.003


def shock_front_position(step: int, nx: int = 512, steps: int = 30) -> float:
    """The x index (in voxels, fractional) of the shock front of :func:`shock_wave` at ``step``.

    ``x_front = nx * (0.06 + 0.84 * step / (steps - 1))`` (``0.06 * nx`` when ``steps == 1``).
    Every voxel with x index ``>= x_front`` holds the initial state of step 0, bit for bit.
    """
    nx = _check_count("nx", nx)
    steps = _check_count("steps", steps)
    step = _check_step(step, steps)
    return nx * (_FRONT_START + (_FRONT_END - _FRONT_START) * _progress(step, steps))


def _interface_perturbation(rng: np.random.Generator, ny: int, nz: int) -> np.ndarray:
    """A random periodic surface over (z, y) with maximum |value| 1: a sum of modes of one to
    four periods across the section, with amplitudes falling as 1/k."""
    y = np.arange(ny, dtype=np.float64) / ny
    z = np.arange(nz, dtype=np.float64) / nz
    surface = np.zeros((nz, ny))
    for kz in range(-4, 5):
        for ky in range(0, 5):
            k = math.hypot(ky, kz)
            if k < 1.0 or k > 4.0 or (ky == 0 and kz < 0):  # (0, -k) repeats (0, k)
                continue
            amplitude = rng.uniform(0.5, 1.5) / k
            phase = rng.uniform(0.0, 2.0 * math.pi)
            surface += amplitude * np.cos(
                2.0 * math.pi * (kz * z[:, None] + ky * y[None, :]) + phase
            )
    peak = np.abs(surface).max()
    return (surface / peak if peak > 0.0 else surface).astype(np.float32)


class _ShockScene:
    """The fixed geometry and noise fields of one shock_wave series."""

    def __init__(self, nx: int, ny: int, nz: int, steps: int, seed: int):
        rng = np.random.default_rng(seed)
        self.nx, self.steps = nx, steps
        self.rng = rng
        section = min(ny, nz)
        self.perturbation = _interface_perturbation(rng, ny, nz)
        self.interface_start = nx * (_INTERFACE_X + _INTERFACE_AMPLITUDE * self.perturbation)
        self.interface_thickness = max(1.0, _INTERFACE_THICKNESS * nx)
        self.shock_thickness = max(1.0, _SHOCK_THICKNESS * nx)
        front_speed = nx * (_FRONT_END - _FRONT_START)  # voxels per unit of progress
        self.hit_progress = (self.interface_start - _FRONT_START * nx) / front_speed
        shape = (nz, ny, nx)
        self.static = 1.0 + np.float32(_STATIC_RIPPLE) * _smooth_noise(
            rng, shape, max(1.0, section / 16)
        )
        self.acoustic = _smooth_noise(rng, shape, max(1.0, section / 10))
        self.mixing = _smooth_noise(rng, shape, max(0.7, section / 40))
        self.x = np.arange(nx, dtype=np.float32)
        self.initial = self._initial_density()

    def _initial_density(self) -> np.ndarray:
        fraction = self._heavy_fraction(self.x, self.interface_start)
        density = LIGHT_GAS + np.float32(HEAVY_GAS - LIGHT_GAS) * fraction
        return np.ascontiguousarray(density * self.static, dtype=np.float32)

    def _heavy_fraction(self, x: np.ndarray, interface: np.ndarray) -> np.ndarray:
        """The heavy gas's share at x for an interface at x = interface[z, y]."""
        width = self.interface_thickness
        return _smoothstep((x[None, None, :] - interface[:, :, None] + width) / (2.0 * width))

    def step(self, t: int, out: np.ndarray) -> None:
        """Write step t into out (nz, ny, nx)."""
        front = shock_front_position(t, self.nx, self.steps)
        behind = min(self.nx, math.ceil(front))  # voxels [0, behind) are behind the front
        # A copy of one array: the fluid ahead of the front is bit-identical at every step.
        out[:, :, behind:] = self.initial[:, :, behind:]
        if behind == 0:
            return
        shocked = self._shocked_density(_progress(t, self.steps), behind)
        self._blend_front(out, shocked, front, behind)

    def _shocked_density(self, progress: float, behind: int) -> np.ndarray:
        """Density over x in [0, behind) once the front has passed: shocked light gas, the
        moving and mixing interface, shocked heavy gas."""
        nx = self.nx
        # Time since the front reached each column's interface, in units of progress.
        since_hit = np.maximum(np.float32(progress) - self.hit_progress, np.float32(0.0))
        interface = self.interface_start + np.float32(nx) * since_hit * np.float32(
            _INTERFACE_SPEED + _INTERFACE_AMPLITUDE * _INTERFACE_GROWTH * self.perturbation
        )
        half_width = float(nx * _MIXING_WIDTH * math.sqrt(float(since_hit.max())))
        reach = max(self.interface_thickness, half_width)
        lo = int(np.clip(math.floor(float(interface.min()) - reach), 0, behind))
        hi = int(np.clip(math.ceil(float(interface.max()) + reach) + 1, lo, behind))

        # Outside [lo, hi) the fraction is exactly 0 or 1, so only the layer is computed.
        fraction = np.empty(interface.shape + (behind,), dtype=np.float32)
        fraction[:, :, :lo] = 0.0
        fraction[:, :, hi:] = 1.0
        if hi > lo:
            fraction[:, :, lo:hi] = self._mixed_fraction(interface, since_hit, lo, hi)
        density = np.float32(LIGHT_GAS_SHOCKED) + np.float32(
            HEAVY_GAS_SHOCKED - LIGHT_GAS_SHOCKED
        ) * fraction
        density *= self.static[:, :, :behind]
        density *= 1.0 + np.float32(_ACOUSTIC_RIPPLE) * self._acoustic_sample(behind)
        return density

    def _mixed_fraction(self, interface, since_hit, lo: int, hi: int) -> np.ndarray:
        """Heavy-gas fraction over x in [lo, hi): the smoothed interface plus small-scale
        mixing, fresh every step, inside a layer that widens with the time since the hit."""
        x = self.x[lo:hi]
        fraction = self._heavy_fraction(x, interface)
        half_width = np.float32(self.nx * _MIXING_WIDTH) * np.sqrt(since_hit)[:, :, None]
        distance = x[None, None, :] - interface[:, :, None]
        inside = np.clip(1.0 - (distance / np.maximum(half_width, np.float32(1e-6))) ** 2, 0, 1)
        envelope = np.where(half_width > 0.0, inside * inside, np.float32(0.0))
        fraction += np.float32(_MIXING_STRENGTH) * envelope * self._mixing_sample(lo, hi)
        return np.clip(fraction, 0.0, 1.0)

    def _mixing_sample(self, lo: int, hi: int) -> np.ndarray:
        """The mixing noise at a random offset, so that it changes completely every step."""
        nz, ny, nx = self.mixing.shape
        dz, dy, dx = (int(self.rng.integers(n)) for n in (nz, ny, nx))
        zi = (np.arange(nz) + dz) % nz
        yi = (np.arange(ny) + dy) % ny
        xi = (np.arange(lo, hi) + dx) % nx
        return self.mixing[np.ix_(zi, yi, xi)]

    def _acoustic_sample(self, behind: int) -> np.ndarray:
        """Sound behind the front: the acoustic field shifted along x by a random offset."""
        nx = self.nx
        shift = int(self.rng.integers(nx))
        return np.take(self.acoustic, (np.arange(behind) + shift) % nx, axis=2)

    def _blend_front(self, out: np.ndarray, shocked: np.ndarray, front: float, behind: int):
        """Shocked state behind the front, with a thin ramp up to it; the ramp stays strictly
        behind the front so that the fluid ahead keeps its initial values exactly."""
        ramp_start = max(0, math.floor(front - self.shock_thickness))
        out[:, :, :ramp_start] = shocked[:, :, :ramp_start]
        if ramp_start < behind:
            x = self.x[ramp_start:behind]
            weight = _smoothstep((np.float32(front) - x) / np.float32(self.shock_thickness))
            initial = self.initial[:, :, ramp_start:behind]
            out[:, :, ramp_start:behind] = initial + (shocked[:, :, ramp_start:] - initial) * weight


def shock_wave(nx: int = 512, ny: int = 64, nz: int = 64, steps: int = 30, seed: int = 0
               ) -> np.ndarray:
    """A planar shock sweeping through a randomly perturbed contact surface (Richtmyer-Meshkov).

    Physical analogue: density in a shock tube.  Light gas (about 1.0) on the left meets heavy
    gas (about 2.6) at a contact surface near x = 0.22 nx, rippled with a random perturbation of
    one to four periods across the section.  A planar shock moves along +x at constant speed,
    from x = 0.06 nx at the first step to x = 0.90 nx at the last (:func:`shock_front_position`),
    compressing the light gas to about 1.9 and the heavy gas to about 3.7.  Once the shock has
    passed a point of the interface, the interface moves along +x at a quarter of the shock
    speed, its perturbation grows, and a mixing layer around it widens with small-scale mixing
    that changes every step.

    Values lie in about [0.97, 3.8].  Arrays are float32 of shape ``(steps, nz, ny, nx)``.

    Character: every voxel ahead of the front (x index >= the front position) holds its initial
    value exactly, at every step, so any brick ahead of the front has temporal error 0 over any
    span.  The uniform regions carry a static ripple of relative size 0.004 (spatial coefficient
    of variation of a 32^3 brick there about 0.003-0.004: nonzero, below 0.01); the region behind
    the front also carries sound of relative size 0.003 that changes every step (temporal
    coefficient of variation of such a brick about 0.002 from one step to the next, below
    0.01).  Only the bricks the front crosses and those of the mixing interface change by more:
    at a temporal tolerance of 0.01 about one 32^3 brick in seven (6% to 23%) needs new data
    from one step to the next, that is, has temporal error >= 0.01 over [t-1, t].
    """
    nx = _check_count("nx", nx)
    ny = _check_count("ny", ny)
    nz = _check_count("nz", nz)
    steps = _check_count("steps", steps)
    seed = _check_seed(seed)
    scene = _ShockScene(nx, ny, nz, steps, seed)
    out = np.empty((steps, nz, ny, nx), dtype=np.float32)
    for t in range(steps):
        scene.step(t, out[t])
    return out


# ----------------------------------------------------------------------------- shear flow
# Mean profile across y: a tanh step from the slow stream to the fast one.
_SLOW_STREAM = 0.75
_FAST_STREAM = 1.45
_LAYER_THICKNESS = 0.06  # fraction of n
_LAYER_DISPLACEMENT = 0.05  # standard deviation of the layer's displacement, fraction of n
# Relative size of the turbulent fluctuation outside and at the centre of the layer; below 1,
# so that values stay strictly positive.
_OUTER_FLUCTUATION = 0.30
_LAYER_FLUCTUATION = 0.45
# Wavenumbers in periods per domain; the finest is clipped below the grid's Nyquist limit.
_TURBULENCE_WAVENUMBERS = (2, 24)
_DISPLACEMENT_WAVENUMBERS = (1, 6)
_ADVECTION_SPEED = 0.02  # mean streamwise advection, fraction of n per step


class _FourierModes:
    """A random real field on a periodic grid of n points per axis (2-D or 3-D, the last axis
    streamwise), from modes with streamwise wavenumber kx >= 1 and |k| in [k_lo, k_hi], an
    energy spectrum falling as k^(-5/3), phases turning at random rates and advected along the
    last axis.  Synthesised by one inverse FFT per step."""

    def __init__(self, rng, n: int, ndim: int, wavenumbers: tuple[int, int],
                 turn_rate: tuple[float, float]):
        self.shape = (n,) * ndim
        k_lo, k_hi = wavenumbers
        k_hi = min(k_hi, (n - 1) // 2)  # keep +k and -k on distinct bins, below Nyquist
        k_lo = min(k_lo, k_hi)
        self.empty = k_hi < 1
        if self.empty:
            return
        k = np.arange(-k_hi, k_hi + 1)
        grids = np.meshgrid(*([k] * (ndim - 1)), np.arange(1, k_hi + 1), indexing="ij")
        magnitude = np.sqrt(sum(g.astype(np.float64) ** 2 for g in grids))
        keep = (magnitude >= k_lo) & (magnitude <= k_hi)
        grids = [g[keep] for g in grids]
        magnitude = magnitude[keep]
        self.bins = tuple(g % n for g in grids[:-1]) + (grids[-1],)
        # Energy E(k) ~ k^(-5/3) spread over a shell of area ~ k^(ndim - 1).
        self.amplitude = magnitude ** (-(5.0 / 3.0 + ndim - 1) / 2.0)
        self.phase = rng.uniform(0.0, 2.0 * math.pi, magnitude.size)
        low, high = turn_rate
        # Small eddies turn over faster (rate ~ k^(2/3) in Kolmogorov's picture; milder here).
        self.turn_rate = rng.uniform(low, high, magnitude.size) * (magnitude / k_lo) ** (1 / 3)
        self.advection = 2.0 * math.pi * grids[-1] * _ADVECTION_SPEED
        # irfftn divides by n^ndim and each stored mode stands for itself and its conjugate.
        self.scale = n**ndim / math.sqrt(2.0 * float(np.sum(self.amplitude**2)))
        self.spectrum = np.zeros(self.shape[:-1] + (n // 2 + 1,), dtype=np.complex64)

    def field(self, t: int) -> np.ndarray:
        """The field at step t, zero mean and unit standard deviation."""
        if self.empty:
            return np.zeros(self.shape, dtype=np.float32)
        phase = self.phase + (self.turn_rate - self.advection) * t
        self.spectrum[self.bins] = self.amplitude * self.scale * np.exp(1j * phase)
        axes = tuple(range(len(self.shape)))
        return np.fft.irfftn(self.spectrum, s=self.shape, axes=axes).astype(np.float32, copy=False)


def shear_flow(n: int = 128, steps: int = 40, seed: int = 0) -> np.ndarray:
    """A turbulent shear layer between a slow and a fast stream.

    Physical analogue: speed magnitude in a temporally developing mixing layer.  The streams run
    along x; the mean speed is a tanh step across y, from about 0.75 below the mid-plane to
    about 1.45 above it, over a thickness of 0.06 n.  Large eddies (one to six periods per
    domain) displace the layer by about 0.05 n; smaller eddies (two to 24 periods per domain,
    energy spectrum ~ k^(-5/3)) modulate the speed by about 18% outside the layer and 27% inside
    it.  Eddies lose their shape within about one step and are advected along x by 0.02 n per
    step.

    Values lie in about [0.4, 2.1].  Arrays are float32 of shape ``(steps, n, n, n)``.

    Character: little coherence of either kind.  The spatial coefficient of variation of a 32^3
    brick is about 0.12 to 0.4 (median 0.2) and its temporal coefficient of variation over two
    steps about 0.09 to 0.18 (median 0.12), more over longer spans.
    """
    n = _check_count("n", n)
    steps = _check_count("steps", steps)
    seed = _check_seed(seed)
    rng = np.random.default_rng(seed)
    eddies = _FourierModes(rng, n, 3, _TURBULENCE_WAVENUMBERS, turn_rate=(0.8, 2.2))
    # Large eddies flap the layer: a displacement of its mid-surface over (z, x).
    flapping = _FourierModes(rng, n, 2, _DISPLACEMENT_WAVENUMBERS, turn_rate=(0.4, 1.0))

    y = np.arange(n, dtype=np.float32)[None, :, None]
    centre = np.float32((n - 1) / 2)
    thickness = np.float32(max(1.0, _LAYER_THICKNESS * n))
    layer = 1.0 / np.cosh((y - centre) / (3.0 * thickness)) ** 2
    fluctuation = np.float32(_OUTER_FLUCTUATION) + np.float32(
        _LAYER_FLUCTUATION - _OUTER_FLUCTUATION
    ) * layer
    mean_speed = np.float32((_FAST_STREAM + _SLOW_STREAM) / 2)
    half_difference = np.float32((_FAST_STREAM - _SLOW_STREAM) / 2)
    shift = np.float32(_LAYER_DISPLACEMENT * n)

    out = np.empty((steps, n, n, n), dtype=np.float32)
    for t in range(steps):
        # In place, into the output: this loop dominates the generation time.
        speed = out[t]
        np.multiply(flapping.field(t)[:, None, :], shift, out=speed)
        speed += y - centre
        speed /= thickness
        np.tanh(speed, out=speed)
        speed *= half_difference
        speed += mean_speed
        # A soft clip to (-1, 1), cheaper than tanh: keeps every value strictly positive.
        eddy = eddies.field(t)
        modulation = np.sqrt(eddy * eddy + 1.0)
        np.divide(eddy, modulation, out=modulation)
        modulation *= fluctuation
        modulation += 1.0
        speed *= modulation
    return out


# ----------------------------------------------------------------------------- delta wing
# Background in normalised coordinates u, v, w in [0, 1] (x, y, z): gentle gradients, so that
# the spatial coefficient of variation of a 32^3 brick stays within about 0.002-0.015.
_BACKGROUND_MEAN = 0.9
_BACKGROUND_CHORDWISE = 0.10  # rise along y
_BACKGROUND_SPANWISE = 0.03  # cos(pi u) along x
_BACKGROUND_NORMAL = 0.02  # (1 - w)^2 along z
_BACKGROUND_RANDOM = 0.01  # random modes of one period per domain
_BACKGROUND_DRIFT = 2e-4  # relative size of the slow unsteadiness of the whole field
_DRIFT_PERIOD = 60.0  # steps
# The leading-edge vortex: a tube along y whose core (centre in fractions of nx and nz) moves
# outboard and up along the chord and precesses slowly around that path.
_CORE_X = (0.22, 0.08)  # centre x = nx * (a + b v)
_CORE_Z = (0.30, 0.06)
_CORE_RADIUS = 0.05  # fraction of min(nx, nz), at the apex and the first step
_CORE_RADIUS_CHORDWISE = 0.6  # relative growth from apex to trailing edge
_CORE_GROWTH = 0.005  # relative growth of the core per step
_CORE_PEAK = 0.9  # at the apex; falls by a fifth to the trailing edge
_PRECESSION_RADIUS = 0.03  # fraction of min(nx, nz)
_PRECESSION_PERIOD = 100.0  # steps per turn
_PRECESSION_TWIST = 1.5  # turns of the precession phase along the chord


def _wing_background(rng, u, v, w) -> np.ndarray:
    """A smooth, static field over (z, y, x)."""
    u, v, w = u[None, None, :], v[None, :, None], w[:, None, None]
    field = (
        _BACKGROUND_MEAN
        + _BACKGROUND_CHORDWISE * v
        + _BACKGROUND_SPANWISE * np.cos(math.pi * u)
        + _BACKGROUND_NORMAL * (1.0 - w) ** 2
    )
    for _ in range(3):  # one period per domain in a random direction and phase
        a, b, c = rng.uniform(-1.0, 1.0, 3)
        phase = rng.uniform(0.0, 2.0 * math.pi)
        field = field + _BACKGROUND_RANDOM / 3 * np.cos(math.pi * (a * u + b * v + c * w) + phase)
    return np.ascontiguousarray(field, dtype=np.float32)


def _vortex(x, z, v, nx: int, nz: int, t: int, precession_phase: float) -> np.ndarray:
    """Vortex strength over (z, y, x) at step t: a Gaussian core around a precessing path."""
    cross = min(nx, nz)
    angle = precession_phase + 2.0 * math.pi * (t / _PRECESSION_PERIOD + _PRECESSION_TWIST * v)
    wobble = _PRECESSION_RADIUS * cross
    centre_x = nx * (_CORE_X[0] + _CORE_X[1] * v) + wobble * np.cos(angle)
    centre_z = nz * (_CORE_Z[0] + _CORE_Z[1] * v) + wobble * np.sin(angle)
    radius = (
        _CORE_RADIUS * cross * (1.0 + _CORE_RADIUS_CHORDWISE * v) * (1.0 + _CORE_GROWTH * t)
    )
    peak = _CORE_PEAK * (1.0 - 0.2 * v)
    dx = x[None, None, :] - centre_x[None, :, None]
    dz = z[:, None, None] - centre_z[None, :, None]
    r2 = (dx * dx + dz * dz) / (2.0 * radius * radius)[None, :, None]
    return (peak[None, :, None] * np.exp(-r2)).astype(np.float32)


def delta_wing(nx: int = 67, ny: int = 209, nz: int = 49, steps: int = 50, seed: int = 0
               ) -> np.ndarray:
    """A smooth flow field around a delta wing, in computational space, with a leading-edge vortex.

    Physical analogue: vorticity magnitude on the body-fitted grid of a delta wing at high
    angle of attack (the wing surface is the z = 0 face, the chord runs along y).  The
    background varies gently (about 0.86 to 1.06); a vortex tube along y, with a Gaussian core of
    radius 0.05 to 0.08 of min(nx, nz) and a peak of 0.9 to 0.7 above the background, follows a
    path that moves outboard and up along the chord.  The core precesses slowly around that path
    (one turn per 100 steps, radius 0.03 min(nx, nz)) and grows by 0.5% per step; the whole field
    drifts by 0.02% (period 60 steps).

    Values lie in about [0.85, 1.9].  Arrays are float32 of shape ``(steps, nz, ny, nx)``.

    Character: highly coherent in space and in time.  Away from the vortex (five bricks in six
    at the default size) a 32^3 brick has a spatial coefficient of variation of about 0.002 to
    0.015 and a temporal coefficient of variation below 0.0005 over any span.  The bricks the
    vortex runs through have a spatial coefficient of variation of about 0.13 and change slowly:
    temporal coefficient of variation about 0.0005 over two steps, 0.002 over eight and 0.015
    over the whole series.
    """
    nx = _check_count("nx", nx)
    ny = _check_count("ny", ny)
    nz = _check_count("nz", nz)
    steps = _check_count("steps", steps)
    seed = _check_seed(seed)
    rng = np.random.default_rng(seed)
    u, v, w = (np.linspace(0.0, 1.0, n) for n in (nx, ny, nz))  # [0.0] for a single voxel
    background = _wing_background(rng, u, v, w)
    precession_phase = rng.uniform(0.0, 2.0 * math.pi)
    drift_phase = rng.uniform(0.0, 2.0 * math.pi)
    x = np.arange(nx, dtype=np.float64)
    z = np.arange(nz, dtype=np.float64)

    out = np.empty((steps, nz, ny, nx), dtype=np.float32)
    for t in range(steps):
        drift = 1.0 + _BACKGROUND_DRIFT * math.sin(2.0 * math.pi * t / _DRIFT_PERIOD + drift_phase)
        np.multiply(background, np.float32(drift), out=out[t])
        out[t] += _vortex(x, z, v, nx, nz, t, precession_phase)
    return out


# ----------------------------------------------------------------------------- registry
DATASETS = {"shock_wave": shock_wave, "shear_flow": shear_flow, "delta_wing": delta_wing}


def _generator(name: object):
    if not isinstance(name, str) or name not in DATASETS:
        known = ", ".join(sorted(DATASETS))
        raise ParameterError(f"unknown dataset {name!r}; known datasets: {known}")
    return DATASETS[name]


def load(name: str, **kwargs) -> np.ndarray:
    """Generate the data set ``name`` (a key of :data:`DATASETS`) with the generator's keyword
    arguments, for example ``load("shock_wave", nx=128, ny=32, nz=32, steps=8)``."""
    return _generator(name)(**kwargs)


def describe(name: str) -> str:
    """The physical analogue, value range and character of the data set ``name``."""
    return inspect.getdoc(_generator(name)) or ""
