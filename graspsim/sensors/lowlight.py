"""The low-light colour sensor model, applied to the rendered image treated as linear irradiance.

The renderer's 8-bit output is linearised (gamma 2.2), then exposed like a real sensor: auto-gain brings the
frame's mean towards a target, but only up to a maximum gain; photo-electrons are Poisson with a full well of
`full_well_e` electrons at unit gain; read noise is Gaussian in electrons; both are amplified by the gain;
the result is clipped, gamma-encoded and quantised to 8 bits.  A dim frame therefore comes out dark (the
gain saturates) and noisy (few electrons, amplified), as real low-light frames do; a bright frame is nearly
untouched.  The figures follow the physical form in TECH-NOTES ("Unprocessing images", Brooks et al. 2019).

Shot noise is exact Poisson for the levels where fewer than POISSON_BELOW_E electrons arrive (the dark ones,
where its shape matters) and its normal approximation above, so a bright level's electrons are
N(mean, mean + read noise^2).  How it is computed: every pixel is independent and its output distribution
depends only on its input level and the frame's gain, so per gain the model tabulates, for each of the 256
input levels, the exact distribution of the output level (Gaussian levels in closed form; Poisson levels as
the Poisson pmf convolved with the read noise), and each pixel is one inverse-CDF lookup from a uniform draw:
the draw's leading 12 bits pick a table cell, and the few pixels whose cell holds a step of the CDF are
resolved with a further float64 uniform.  Same model as drawing electrons, at a fraction of the cost; the
tables of the last few gains are kept (a normal frame's gain is 1, a dim frame's max_gain).  The encoding is
exact: the output is round((2**bits - 1) x ** (1 / 2.2)) of the clipped exposure x.
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.special import gammaln, ndtr, xlogy

from graspsim.errors import SpecError

GAMMA = 2.2
POISSON_BELOW_E = 50.0
_LINEARISE = (np.arange(256) / 255.0) ** GAMMA  # (v / 255) ** 2.2 for the 256 input levels
_BIN_BITS = 12  # a uniform draw's leading bits index the sampling table
_BINS = 1 << _BIN_BITS
_AMBIGUOUS = 1 << 8  # flag in a table cell: a CDF step falls inside the cell, so its pixels need a finer draw
_POISSON_COUNTS = 200  # electron counts tabulated for a Poisson level (mean < 50: the mass above is < 1e-40)
_NEGLIGIBLE = 1e-150  # set to 0 before the Poisson convolution, so no product there is subnormal
_MAP_COLS = 2048  # cv2.remap needs both image dimensions below SHRT_MAX: the lookup runs on rows of this width
_REMAP_MAX_ROWS = 32766


@dataclass(frozen=True)
class ColourSensorModel:
    full_well_e: float = 4000.0  # electrons for a full-scale pixel at unit gain
    read_noise_e: float = 3.0  # Gaussian read noise, electrons rms
    max_gain: float = 16.0  # auto-gain stops here (ISO ceiling)
    target_mean: float = 0.18  # auto-gain aims the linear frame mean at mid-grey
    bits: int = 8

    def __post_init__(self) -> None:
        checks = (
            ("full_well_e", self.full_well_e > 0, "must be > 0"),
            ("read_noise_e", self.read_noise_e >= 0, "must be >= 0"),
            ("max_gain", self.max_gain >= 1, "must be >= 1"),
            ("target_mean", 0 < self.target_mean <= 1, "must be in (0, 1]"),
            ("bits", isinstance(self.bits, int) and 1 <= self.bits <= 8, "must be an integer in 1..8 (uint8 out)"),
        )
        for name, ok, reason in checks:
            if not ok:
                raise SpecError("ColourSensorModel", name, getattr(self, name), reason)

    def gain_for(self, linear: np.ndarray) -> float:
        """Auto-gain for a linear frame: its mean towards target_mean, within [1, max_gain]."""
        return self._gain_for_mean(float(linear.mean()))

    def gain_for_levels(self, rgb: np.ndarray) -> float:
        """gain_for of the linearised uint8 frame, from its histogram (no linear frame is built)."""
        counts = cv2.calcHist([_as_2d(rgb)], [0], None, [256], [0, 256]).ravel().astype(np.float64)
        return self._gain_for_mean(float(counts @ _LINEARISE) / max(rgb.size, 1))

    def _gain_for_mean(self, mean: float) -> float:
        return float(np.clip(self.target_mean / max(mean, 1e-9), 1.0, self.max_gain))

    def apply(self, rgb: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        """A noisy 8-bit frame (same shape) and the gain used."""
        if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8:
            raise SpecError("ColourSensorModel.apply", "rgb", getattr(rgb, "dtype", type(rgb)), "must be uint8")
        levels = np.ascontiguousarray(rgb)
        gain = self.gain_for_levels(levels)
        return _sampling_table(self, gain).sample(levels, rng), gain

    def output_cdf(self, gain: float) -> np.ndarray:
        """P(output level <= k | input level v), shape (256, 2**bits - 1): the distribution apply draws from."""
        top = 2**self.bits - 1
        # the output is <= k exactly when the clipped exposure lies below the encoded boundary of k and k + 1;
        # in electrons, since exposure = electrons * gain / full_well_e
        bounds_e = ((np.arange(top) + 0.5) / top) ** GAMMA * (self.full_well_e / gain)
        expected = _LINEARISE * self.full_well_e
        few = expected.astype(np.float32) < POISSON_BELOW_E
        cdf = np.empty((256, top))
        many = expected[~few, None]
        cdf[~few] = ndtr((bounds_e[None, :] - many) / np.sqrt(many + self.read_noise_e**2))  # monotone in k
        # a sum of rounded products: kept within [0, 1] and monotone, as the table's construction needs
        cdf[few] = np.maximum.accumulate(np.clip(self._poisson_cdf(expected[few], bounds_e), 0.0, 1.0), axis=1)
        return cdf

    def _poisson_cdf(self, expected: np.ndarray, bounds_e: np.ndarray) -> np.ndarray:
        """P(Poisson(expected) + read noise < bound) per level and bound: the pmf over the read-noise CDF."""
        counts = np.arange(_POISSON_COUNTS, dtype=np.float64)
        pmf = np.exp(xlogy(counts[None, :], expected[:, None]) - expected[:, None] - gammaln(counts + 1.0))
        # bounds beyond the largest count by 40 read-noise sigmas are passed with certainty (to 1e-300)
        near = int(np.searchsorted(bounds_e, counts[-1] + 40.0 * self.read_noise_e, side="right"))
        if self.read_noise_e > 0:
            below = ndtr((bounds_e[None, :near] - counts[:, None]) / self.read_noise_e)
        else:
            below = (counts[:, None] < bounds_e[None, :near]).astype(np.float64)
        # subnormal tails (far below any probability a frame can show) would make the product ~50x slower
        pmf[pmf < _NEGLIGIBLE] = 0.0
        below[below < _NEGLIGIBLE] = 0.0
        cdf = np.ones((expected.size, bounds_e.size))
        # numpy's own loop, not BLAS: a multi-threaded BLAS call on a busy machine can take 100x longer
        cdf[:, :near] = np.einsum("lj,jk->lk", pmf, below)
        return cdf


@dataclass(frozen=True)
class _SamplingTable:
    """Inverse CDFs of the output level, one row per input level.

    cells[v, m]: the output level of a uniform draw at m / _BINS, with _AMBIGUOUS set where a step of the CDF
    falls inside [m, m + 1) / _BINS.  offset_cdf: row v of the CDF plus v, flattened, so one searchsorted
    resolves the ambiguous pixels of every level at once."""

    cells: np.ndarray  # uint16 (256, _BINS)
    offset_cdf: np.ndarray  # float64 (256 * top,)
    top: int

    def sample(self, levels: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        n = levels.size
        coords, cells, marks = _scratch(n)
        np.right_shift(_random_words(rng, n), 16 - _BIN_BITS, out=coords[:n, 0])  # leading bits: a table column
        coords[:n, 1] = levels.reshape(-1)  # the input level: a table row
        cv2.remap(self.cells, coords.view(np.int16).reshape(cells.shape + (2,)), None, cv2.INTER_NEAREST, dst=cells)
        found = cells.reshape(-1)[:n]
        out = found.astype(np.uint8)  # the low byte: the output level
        ambiguous = np.flatnonzero(np.greater_equal(found, _AMBIGUOUS, out=marks))
        if ambiguous.size:
            level = levels.reshape(-1)[ambiguous].astype(np.intp)
            uniform = (coords[ambiguous, 0] + rng.random(ambiguous.size)) / _BINS
            passed = np.searchsorted(self.offset_cdf, level + uniform, side="right") - level * self.top
            out[ambiguous] = np.clip(passed, 0, self.top)
        return out.reshape(levels.shape)


def _random_words(rng: np.random.Generator, n: int) -> np.ndarray:
    """n uniform uint16 words: the bit generator's raw 64-bit output split in four (MT19937's raw output has
    32 bits, so it goes through integers)."""
    if isinstance(rng.bit_generator, np.random.MT19937):
        return rng.integers(0, 1 << 16, n, dtype=np.uint16)
    return rng.bit_generator.random_raw(-(-n // 4)).view(np.uint16)[:n]


_SCRATCH = threading.local()


def _scratch(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-thread work arrays for n values: remap's (x, y) coordinates and its output, padded to whole rows,
    and a mask.  Reused because a fresh multi-megabyte array can pay its page faults on every frame."""
    cached = getattr(_SCRATCH, "arrays", None)
    if cached is not None and cached[0] == n:
        return cached[1:]
    rows = max(-(-n // _MAP_COLS), 1)
    if rows > _REMAP_MAX_ROWS:
        raise SpecError("ColourSensorModel.apply", "rgb size", n, "frame too large for the sampler")
    coords = np.zeros((rows * _MAP_COLS, 2), np.uint16)  # the padding stays (0, 0): a valid cell, never read
    cells = np.empty((rows, _MAP_COLS), np.uint16)
    marks = np.empty(n, bool)
    _SCRATCH.arrays = (n, coords, cells, marks)
    return coords, cells, marks


@functools.lru_cache(maxsize=4)
def _sampling_table(model: ColourSensorModel, gain: float) -> _SamplingTable:
    """The table for one gain; cached, since a normal frame's gain is 1 and a dim frame's max_gain."""
    cdf = model.output_cdf(gain)
    levels, top = cdf.shape
    scaled = cdf * _BINS  # exact: _BINS is a power of two
    # a bin [m, m + 1) / _BINS starts with the output level #{k: scaled_k <= m}; runs of bins per output level:
    starts = np.ceil(scaled).astype(np.intp)
    edges = np.concatenate([np.zeros((levels, 1), np.intp), starts, np.full((levels, 1), _BINS)], axis=1)
    outputs = np.tile(np.arange(top + 1, dtype=np.uint16), levels)
    cells = np.repeat(outputs, np.diff(edges, axis=1).ravel())
    # a bin holding a step strictly inside it (a scaled CDF value that is no integer) is ambiguous: its
    # pixels are resolved by a finer draw
    rows, steps = np.nonzero(starts != scaled)
    cells[rows * _BINS + starts[rows, steps] - 1] |= _AMBIGUOUS
    offset = (cdf + np.arange(levels)[:, None]).ravel()
    cells.flags.writeable = offset.flags.writeable = False  # shared by every caller of this gain
    return _SamplingTable(cells.reshape(levels, _BINS), offset, top)


def _as_2d(levels: np.ndarray) -> np.ndarray:
    """A 2-D view for OpenCV's histogram (rows x everything else)."""
    return levels.reshape(levels.shape[0], -1) if levels.ndim >= 2 else levels.reshape(1, -1)
