"""The four terrains of the paper (SPEC §4) plus an infinite plane, as MJCF fragments.

Everything extends forward along +x with the centre line at y = 0; the surface is z = 0 at the
spawn point. Start at terrain_mjcf. Collision cost decides the representation: flat ground is
one box whose top is z = 0; the hill ridges and the stair ramps are convex prisms (meshes
extruded along y) on boxes, which are exactly the piecewise-linear profiles of SPEC §4 and far
cheaper than a height field; only rugged, which needs one, is a height field (2-D Perlin fBm
computed here in numpy with a fixed seed). surface_height(name, x) gives the profile of the
prism terrains and rugged_heights() the rugged grid, for tests and for the height-field
variants that `python bench.py sim` measures against.

    >>> terrain_mjcf("flat").worldbody.count("<geom")
    1
"""

import functools
from dataclasses import dataclass

import numpy as np

TERRAINS = ("flat", "hills", "steps", "rugged")  # the paper's terrains; "plane" is extra. The order is part
# of every run's seed (evolution.stream): append, never reorder

SPAWN_CLEARANCE = 0.1  # m; lowest point of the robot's boxes above z = 0 at the start
BASE_THICKNESS = 0.1  # m; solid ground below the surface (below the lowest vertex of a height field)

FLAT_X = (-1.0, 39.0)  # m; flat strip length
STRIP_X = (-1.0, 19.0)  # m; hills, steps and rugged length
STRIP_HALF_WIDTH = 3.0  # m; flat, hills, steps: y ∈ [−3, 3]

RIDGE_COUNT = 10  # hills
RIDGE_HEIGHT = 0.2  # m
RIDGE_HALF_BASE = 0.408  # m
RIDGE_FIRST = 0.633  # m; x of the first peak / first riser
RIDGE_PERIOD = 2.041  # m; distance between peaks / risers

STEP_COUNT = 9  # risers of the staircase
STEP_RISE = 0.25  # m per riser
STEP_RAMP = 0.408  # m; horizontal length of each riser ramp

RUGGED_HALF_WIDTH = 10.0  # m; rugged height field y ∈ [−10, 10]
RUGGED_VERTICES = 100  # per side of the square height field
RUGGED_NOISE_STEP = 0.6  # noise units per vertex
RUGGED_OCTAVES = 10
RUGGED_PERSISTENCE = 0.5
RUGGED_LACUNARITY = 2.0
RUGGED_SCALE = 0.3  # m per unit of (normalised) fBm
RUGGED_SEED = 0  # fixed: the same terrain in every evaluation and every run
RUGGED_FLAT_X = 0.62  # m; vertices with x < this are flattened to 0 (start zone)
RUGGED_WALL_ROWS = (34, 64)  # vertex rows of the walls: y ≈ −3.13 and y ≈ +2.93
RUGGED_WALL_HEIGHT = 0.6  # m


@dataclass(frozen=True)
class Terrain:
    assets: str  # MJCF inside <asset>
    worldbody: str  # MJCF inside <worldbody>
    spawn_clearance: float = SPAWN_CLEARANCE  # m; lowest robot point above z = 0 at the start


### Profiles (the geometry of SPEC §4 as functions)

def ridge_peaks() -> np.ndarray:
    """x of the hill peaks (m)."""
    return RIDGE_FIRST + RIDGE_PERIOD * np.arange(RIDGE_COUNT)


def riser_starts() -> np.ndarray:
    """x of the start of each of the STEP_COUNT risers (m): where the hills' first peaks are (SPEC §4)."""
    return ridge_peaks()[:STEP_COUNT]


def surface_height(name: str, x) -> np.ndarray:
    """Height of the flat, hills or steps surface at x (any y on the strip)."""
    x = np.asarray(x, dtype=float)[..., None]
    if name == "flat":
        return np.zeros(x.shape[:-1])
    if name == "hills":
        tent = RIDGE_HEIGHT * (1.0 - np.abs(x - ridge_peaks()) / RIDGE_HALF_BASE)
        return np.maximum(tent, 0.0).max(axis=-1)
    if name == "steps":
        start = riser_starts()
        return (STEP_RISE * np.clip((x - start) / STEP_RAMP, 0.0, 1.0)).sum(axis=-1)
    raise ValueError(f"no 1-D profile for terrain {name!r}")


### Perlin fBm noise (Perlin 2002, "Improving noise"), 2-D

def _fade(t):
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def perlin(x: np.ndarray, y: np.ndarray, permutation: np.ndarray) -> np.ndarray:
    """One octave of 2-D gradient noise at points (x, y); gradients (±1, ±1), (±1, 0), (0, ±1)."""
    gradients = np.array([[1, 1], [-1, 1], [1, -1], [-1, -1], [1, 0], [-1, 0], [0, 1], [0, -1]],
                         dtype=float)
    xi, yi = np.floor(x).astype(int), np.floor(y).astype(int)
    xf, yf = x - xi, y - yi

    def corner(dx, dy):
        hashed = permutation[(permutation[(xi + dx) & 255] + yi + dy) & 255]
        g = gradients[hashed & 7]
        return g[..., 0] * (xf - dx) + g[..., 1] * (yf - dy)

    u, v = _fade(xf), _fade(yf)
    bottom = corner(0, 0) + u * (corner(1, 0) - corner(0, 0))
    top = corner(0, 1) + u * (corner(1, 1) - corner(0, 1))
    return bottom + v * (top - bottom)


def fbm(x: np.ndarray, y: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Fractal sum of RUGGED_OCTAVES octaves, normalised by the sum of the amplitudes."""
    permutation = np.tile(rng.permutation(256), 2)
    total, amplitude, frequency, amplitudes = np.zeros_like(x), 1.0, 1.0, 0.0
    for _ in range(RUGGED_OCTAVES):
        total += amplitude * perlin(x * frequency, y * frequency, permutation)
        amplitudes += amplitude
        amplitude *= RUGGED_PERSISTENCE
        frequency *= RUGGED_LACUNARITY
    return total / amplitudes


def rugged_heights() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rugged height field: vertex x (ncol,), y (nrow,) and heights (nrow, ncol), walls included."""
    x = np.linspace(*STRIP_X, RUGGED_VERTICES)
    y = np.linspace(-RUGGED_HALF_WIDTH, RUGGED_HALF_WIDTH, RUGGED_VERTICES)
    col, row = np.meshgrid(np.arange(RUGGED_VERTICES), np.arange(RUGGED_VERTICES))
    noise = fbm(col * RUGGED_NOISE_STEP, row * RUGGED_NOISE_STEP, np.random.default_rng(RUGGED_SEED))
    heights = RUGGED_SCALE * noise  # (nrow, ncol): row ↔ y, column ↔ x
    heights[:, x < RUGGED_FLAT_X] = 0.0
    heights[list(RUGGED_WALL_ROWS), :] = RUGGED_WALL_HEIGHT
    return x, y, heights


### MJCF pieces

def _numbers(values) -> str:
    return " ".join(f"{v:.9g}" for v in np.ravel(values))


def _box(name: str, x: tuple, y: tuple, z: tuple) -> str:
    """An axis-aligned box spanning the given (low, high) ranges."""
    lo, hi = np.array([x[0], y[0], z[0]]), np.array([x[1], y[1], z[1]])
    return (f'<geom name="{name}" type="box" pos="{_numbers((lo + hi) / 2)}" '
            f'size="{_numbers((hi - lo) / 2)}"/>')


def _prism(name: str, profile_xz: list) -> tuple[str, str]:
    """A convex polygon in the x–z plane extruded over the strip width: (asset, geom)."""
    vertices = [(px, sy * STRIP_HALF_WIDTH, pz) for px, pz in profile_xz for sy in (-1, 1)]
    return (f'<mesh name="{name}" vertex="{_numbers(vertices)}"/>',
            f'<geom name="{name}" type="mesh" mesh="{name}"/>')


def _heightfield(name: str, x: np.ndarray, y: np.ndarray, heights: np.ndarray) -> tuple[str, str]:
    """A height field over the grid x (ncol,) × y (nrow,), BASE_THICKNESS below its lowest vertex."""
    low, high = heights.min(), heights.max()
    span = (high - low) or 1.0  # an all-flat field still needs a positive elevation scale
    elevation = (heights - low) / span  # MuJoCo stores [0, 1] and scales by size[2]
    elevation = elevation[::-1]  # MJCF elevation lists the row at +y first
    centre = ((x[0] + x[-1]) / 2, (y[0] + y[-1]) / 2, low)
    size = ((x[-1] - x[0]) / 2, (y[-1] - y[0]) / 2, span, BASE_THICKNESS)
    return (f'<hfield name="{name}" nrow="{len(y)}" ncol="{len(x)}" size="{_numbers(size)}" '
            f'elevation="{_numbers(elevation)}"/>',
            f'<geom name="{name}" type="hfield" hfield="{name}" pos="{_numbers(centre)}"/>')


def _ground(x_range: tuple) -> str:
    """The flat strip: a box whose top face is z = 0."""
    return _box("ground", x_range, (-STRIP_HALF_WIDTH, STRIP_HALF_WIDTH), (-BASE_THICKNESS, 0.0))


def _hills() -> tuple[list, list]:
    assets, geoms = [], [_ground(STRIP_X)]
    for k, peak in enumerate(ridge_peaks()):
        xs = [x for x in (peak - RIDGE_HALF_BASE, peak, peak + RIDGE_HALF_BASE) if x < STRIP_X[1]]
        xs += [STRIP_X[1]] if xs[-1] < peak + RIDGE_HALF_BASE else []  # the last ridge is cut at the end
        profile = [(x, float(surface_height("hills", x))) for x in xs] + [(xs[-1], 0.0)]
        asset, geom = _prism(f"ridge{k}", profile)
        assets.append(asset)
        geoms.append(geom)
    return assets, geoms


def _steps() -> tuple[list, list]:
    """Each riser is a wedge on top of the tread below; each tread is a box to the strip's end."""
    assets, geoms = [], [_ground(STRIP_X)]
    for k, start in enumerate(riser_starts()):
        low, high, end = STEP_RISE * k, STEP_RISE * (k + 1), start + STEP_RAMP
        asset, geom = _prism(f"ramp{k}", [(start, low), (end, high), (end, low)])
        assets.append(asset)
        geoms += [geom, _box(f"tread{k + 1}", (end, STRIP_X[1]),
                             (-STRIP_HALF_WIDTH, STRIP_HALF_WIDTH), (low, high))]
    return assets, geoms


def _rugged() -> tuple[list, list]:
    asset, geom = _heightfield("rugged", *rugged_heights())
    return [asset], [geom]


def _profile_heightfield(name: str) -> tuple[list, list]:
    """Flat, hills or steps as a height field (only for the speed comparison of `python bench.py sim`).
    Hills and steps: 99 columns over the strip put a vertex within 0.4 mm of every kink of the
    profile (spacing 20/98 m ≈ RIDGE_PERIOD / 10), so the surface is the same to that tolerance."""
    x = np.linspace(*FLAT_X, 2) if name == "flat" else np.linspace(*STRIP_X, 99)
    y = np.array([-STRIP_HALF_WIDTH, STRIP_HALF_WIDTH])
    asset, geom = _heightfield(name, x, y, np.tile(surface_height(name, x), (2, 1)))
    return [asset], [geom]


@functools.lru_cache(maxsize=None)  # deterministic, so built once per process
def terrain_mjcf(name: str, heightfield: bool = False) -> Terrain:
    """MJCF fragments of a terrain; deterministic. `heightfield=True` builds flat, hills and steps
    as height fields instead of boxes and prisms (same surface; for measuring collision cost)."""
    if name == "plane":  # infinite plane, the reference fixture's ground: no spawn drop
        return Terrain("", '<geom name="ground" type="plane" size="0 0 1"/>', spawn_clearance=0.0)
    if heightfield and name in ("flat", "hills", "steps"):
        assets, geoms = _profile_heightfield(name)
    elif name == "flat":
        assets, geoms = [], [_ground(FLAT_X)]
    elif name == "hills":
        assets, geoms = _hills()
    elif name == "steps":
        assets, geoms = _steps()
    elif name == "rugged":
        assets, geoms = _rugged()
    else:
        raise ValueError(f"unknown terrain {name!r}; expected one of {TERRAINS + ('plane',)}")
    return Terrain("\n".join(assets), "\n".join(geoms))
