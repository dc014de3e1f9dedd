"""The paper's four terrains as the authors built them (SPEC §4): MuJoCo height fields, made by the
functions of their fork's `revolve2.standards.terrains` (`flat_thin()`, `hills(height=0.2)`,
`steps(height=0.25)` and the rugged `thin_crater((10, 10), 0.3, 0, 0.1)`), plus an infinite plane.

Start at `terrain`. A Terrain is the field's grid of heights as the fork writes it into MuJoCo's
`hfield_data` after compiling (not normalised to [0, 1]: MuJoCo multiplies it by the elevation scale
size[2]), its size and its place. The scene is the fork's world: the field, like the robot, carries
Revolve2's identity pose, the quaternion (0, 0, 0, 1) that MuJoCo reads as (w, x, y, z), a 180° yaw.
So the field's local x and y are the world's −x and −y, its last rows lie at the start (world y ≈ −1)
and the robot travels along world +y (SPEC §3). The rugged noise is the `noise` package's `pnoise2`,
computed here in NumPy in the same single-precision arithmetic (its C code, `_perlin.c`).

    >>> terrain("hills").heights.shape, terrain("hills").size
    ((50, 50), (3.0, 10.0, 100.0, 0.1))
"""

import functools
from dataclasses import dataclass

import numpy as np

TERRAINS = ("flat", "hills", "steps", "rugged")  # the paper's terrains; "plane" is extra. The order is part
# of every run's seed (evolution.stream): append, never reorder

SCENE_QUAT = (0.0, 0.0, 0.0, 1.0)  # MuJoCo (w, x, y, z) of Revolve2's identity pose: a 180° yaw about z.
# The robot's root body and the terrain's geom both carry it, as in the fork's scenes.
SPAWN_HEIGHT = 0.1  # m; the fork's Pose(position=(0, 0, 0.1)): the robot's lowest point above z = 0 at the start
BASE_THICKNESS = 0.1  # m; every field's base_thickness: solid ground below its zero level

# The fork's field functions place the field's centre at y = half-length − 1 (Pose(position=(0, size.y − 1, 0))),
# so every field starts 1 m behind the spawn point (world y = −1) and runs forward 2·half-length − 1 m.
STRIP_HALF_WIDTH = 3.0  # m; flat, hills and steps: Vector2([3.0, length]), x ∈ [−3, 3]

FLAT_HALF_LENGTH = 20.0  # m; flat_thin(length=20.0): y ∈ [−1, 39]
FLAT_VERTICES = 10  # per side, all heights 0
FLAT_ELEVATION = 1.0  # m per unit (size z)

PROFILE_HALF_LENGTH = 10.0  # m; hills and steps (length=10.0): y ∈ [−1, 19]
PROFILE_VERTICES = 50  # num_edges per side: 20 / 49 ≈ 0.408 m between vertices along y
PROFILE_ELEVATION = 100.0  # m per unit: the functions divide the height by 100 and scale by 100
PROFILE_PERIOD = PROFILE_VERTICES / 20  # vertices: a ridge or a riser where j % 2.5 == 0 (every 5th vertex)
HILL_HEIGHT = 0.2  # m; hills(height=0.2): one-vertex ridges, triangular over ±0.408 m
STEP_HEIGHT = 0.25  # m; steps(height=0.25): each riser lifts the rest of the field
PROFILE_FLAT_END = 0.9  # hills: vertices j > 0.9·num_edges are 0 (the start end: no ridge under the robot)
STEP_FLAT_START = 0.03  # steps: vertices j < 0.03·num_edges take no riser

RUGGED_SIZE = (10.0, 10.0)  # m; thin_crater(size=(10, 10)): half-extents, x and y ∈ [−10, 10] about its centre
RUGGED_RUGGEDNESS = 0.3  # m per unit of noise; with curviness 0 also the field's elevation scale
RUGGED_CURVINESS = 0.0  # the bowl's weight: none
RUGGED_GRANULARITY = 0.1  # granularity_multiplier: int(100 · 10 · 0.1) = 100 vertices per side
RUGGED_EDGES_PER_M = 100  # the function's NUM_EDGES ("arbitrary constant to get a nice number of edges")
RUGGED_DENSITY = 1.5  # rugged_heightmap(density=1.5)
RUGGED_C1 = 4.0  # rugged_heightmap's C1: noise coordinates j / num_edges · C1 · size · density = 0.6 · j
RUGGED_OCTAVES = 10  # pnoise2(..., octaves=10); persistence 0.5 and lacunarity 2.0 are pnoise2's defaults
RUGGED_WALL_WIDTH = 3.0  # m; wanted_size: two walls, 3 m apart (world x ≈ ±3), along the whole field
RUGGED_WALL_UNITS = 2.0  # the walls' value: 2 · 0.3 = 0.6 m high
RUGGED_FLAT_END = 0.9  # vertices j > 0.9·num_edges are 0: a flat start zone (world y < 0.62)


@dataclass(frozen=True, eq=False)
class Terrain:
    name: str
    heights: np.ndarray | None  # (nrow, ncol) float32, MuJoCo's hfield_data as the fork writes it; None: a plane
    size: tuple  # hfield size: x and y half-extents (m), elevation scale (m per unit), base thickness (m)
    pos: tuple  # m; the field's centre in the world frame
    spawn_height: float = SPAWN_HEIGHT  # m; the robot's lowest point above z = 0 at the start


### The fork's height maps: heights[x][y] as its functions build them (x: first index, y: second)

def flat_heights() -> np.ndarray:
    """flat_thin(): a 10 × 10 field of zeros."""
    return np.zeros((FLAT_VERTICES, FLAT_VERTICES))


def _periodic(j: int) -> bool:
    """Every PROFILE_PERIOD-th vertex (j % 2.5 == 0, as the fork tests it): where a ridge or a riser is."""
    return j % PROFILE_PERIOD == 0.0


def hills_heights() -> np.ndarray:
    """hills(height=0.2): along y, one vertex of HILL_HEIGHT every 5 vertices, none at the start end."""
    row = [HILL_HEIGHT / PROFILE_ELEVATION if _periodic(j) and not j > PROFILE_VERTICES * PROFILE_FLAT_END
           else 0.0 for j in range(PROFILE_VERTICES)]
    return np.tile(row, (PROFILE_VERTICES, 1))


def steps_heights() -> np.ndarray:
    """steps(height=0.25): along y a staircase, one riser every 5 vertices, built from j = 0 and then
    reversed, so that the field climbs from the start end."""
    row, height = [], 0.0
    for j in range(PROFILE_VERTICES):
        if not j < PROFILE_VERTICES * STEP_FLAT_START and _periodic(j):
            height += STEP_HEIGHT / PROFILE_ELEVATION  # summed as the fork sums it
        row.append(height)
    return np.tile(row[::-1], (PROFILE_VERTICES, 1))


def rugged_heights() -> np.ndarray:
    """thin_crater((10, 10), 0.3, 0, 0.1): pnoise2 at (0.6·y, 0.6·x) (as numpy.fromfunction's
    `lambda y, x` calls it), mixed with the bowl at weight 0 as the fork mixes it, then the start end
    flattened and the two walls raised."""
    n = int(RUGGED_EDGES_PER_M * RUGGED_SIZE[0] * RUGGED_GRANULARITY)  # 100 per side
    first, second = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    noise = pnoise2(second / n * RUGGED_C1 * RUGGED_SIZE[0] * RUGGED_DENSITY,
                    first / n * RUGGED_C1 * RUGGED_SIZE[1] * RUGGED_DENSITY, RUGGED_OCTAVES)
    bowl = 0.0  # the bowl term carries weight RUGGED_CURVINESS = 0: (0.3·noise + 0·bowl) / (0.3 + 0)
    heights = (RUGGED_RUGGEDNESS * noise + RUGGED_CURVINESS * bowl) / (RUGGED_RUGGEDNESS + RUGGED_CURVINESS)
    heights[:, np.arange(n) > n * RUGGED_FLAT_END] = 0.0
    walls = [i for i in range(n) if i in (n / 2 - (RUGGED_WALL_WIDTH / 2) / RUGGED_SIZE[0] * n,
                                          n / 2 + (RUGGED_WALL_WIDTH / 2) / RUGGED_SIZE[0] * n)]
    heights[walls, :] = RUGGED_WALL_UNITS  # rows 35 and 65 of the first index
    return heights


def hfield_data(heights: np.ndarray) -> np.ndarray:
    """The fork's _set_heightmap_values: hfield_data[y·len(heights) + x] = heights[x][y], in MuJoCo's
    single precision; returned as MuJoCo's (nrow, ncol) grid (rows along the field's local y)."""
    return np.ascontiguousarray(np.asarray(heights, dtype=np.float32).T)


### pnoise2 of the `noise` package (Casey Duncan, 1.2.2: _perlin.c, _noise.h), in float32 as its C code

PERM = np.array([  # Ken Perlin's permutation (_noise.h PERM, its first 256 entries; the table repeats them)
    151, 160, 137, 91, 90, 15, 131, 13, 201, 95, 96, 53, 194, 233, 7, 225, 140, 36, 103, 30, 69, 142, 8, 99, 37,
    240, 21, 10, 23, 190, 6, 148, 247, 120, 234, 75, 0, 26, 197, 62, 94, 252, 219, 203, 117, 35, 11, 32, 57, 177,
    33, 88, 237, 149, 56, 87, 174, 20, 125, 136, 171, 168, 68, 175, 74, 165, 71, 134, 139, 48, 27, 166, 77, 146,
    158, 231, 83, 111, 229, 122, 60, 211, 133, 230, 220, 105, 92, 41, 55, 46, 245, 40, 244, 102, 143, 54, 65, 25,
    63, 161, 1, 216, 80, 73, 209, 76, 132, 187, 208, 89, 18, 169, 200, 196, 135, 130, 116, 188, 159, 86, 164, 100,
    109, 198, 173, 186, 3, 64, 52, 217, 226, 250, 124, 123, 5, 202, 38, 147, 118, 126, 255, 82, 85, 212, 207, 206,
    59, 227, 47, 16, 58, 17, 182, 189, 28, 42, 223, 183, 170, 213, 119, 248, 152, 2, 44, 154, 163, 70, 221, 153,
    101, 155, 167, 43, 172, 9, 129, 22, 39, 253, 19, 98, 108, 110, 79, 113, 224, 232, 178, 185, 112, 104, 218, 246,
    97, 228, 251, 34, 242, 193, 238, 210, 144, 12, 191, 179, 162, 241, 81, 51, 145, 235, 249, 14, 239, 107, 49, 192,
    214, 31, 181, 199, 106, 157, 184, 84, 204, 176, 115, 121, 50, 45, 127, 4, 150, 254, 138, 236, 205, 93, 222, 114,
    67, 29, 24, 72, 243, 141, 128, 195, 78, 66, 215, 61, 156, 180] * 2)
GRAD2 = np.array([[1, 1], [-1, 1], [1, -1], [-1, -1], [1, 0], [-1, 0], [1, 0], [-1, 0],  # GRAD3's (x, y)
                  [0, 1], [0, -1], [0, 1], [0, -1], [1, 0], [-1, 0], [0, -1], [0, 1]], dtype=np.float32)
F = np.float32  # the C code's `float`


def _lerp(t, a, b):
    return a + t * (b - a)


def _grad2(hash_, x, y):
    g = GRAD2[hash_ & 15]
    return x * g[..., 0] + y * g[..., 1]


def noise2(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """One octave of 2-D Perlin noise at float32 points, as _perlin.c's noise2 (repeat 1024, base 0:
    no coordinate here reaches the repeat)."""
    floor_x, floor_y = np.floor(x), np.floor(y)
    i, j = floor_x.astype(np.int64), floor_y.astype(np.int64)
    ii, jj = (i + 1) & 255, (j + 1) & 255
    i, j = i & 255, j & 255
    x, y = x - floor_x, y - floor_y
    fx = x * x * x * (x * (x * F(6) - F(15)) + F(10))
    fy = y * y * y * (y * (y * F(6) - F(15)) + F(10))
    A, B = PERM[i], PERM[ii]
    AA, AB, BA, BB = PERM[A + j], PERM[A + jj], PERM[B + j], PERM[B + jj]
    one = F(1)
    return _lerp(fy, _lerp(fx, _grad2(PERM[AA], x, y), _grad2(PERM[BA], x - one, y)),
                 _lerp(fx, _grad2(PERM[AB], x, y - one), _grad2(PERM[BB], x - one, y - one)))


def pnoise2(x, y, octaves: int, persistence: float = 0.5, lacunarity: float = 2.0) -> np.ndarray:
    """noise.pnoise2: the coordinates taken as float (Python's double rounded to single), octaves summed
    in float, total / sum of amplitudes returned as a double."""
    x, y = np.asarray(x, dtype=F), np.asarray(y, dtype=F)
    frequency, amplitude, amplitudes, total = F(1), F(1), F(0), np.zeros_like(x)
    for _ in range(octaves):
        total = total + noise2(x * frequency, y * frequency) * amplitude
        amplitudes = amplitudes + amplitude
        frequency, amplitude = frequency * F(lacunarity), amplitude * F(persistence)
    return (total / amplitudes).astype(float)


### The terrains

def _field(name: str, heights: np.ndarray, half_width: float, half_length: float, elevation: float) -> Terrain:
    return Terrain(name, hfield_data(heights), (half_width, half_length, elevation, BASE_THICKNESS),
                   (0.0, half_length - 1.0, 0.0))


@functools.lru_cache(maxsize=None)  # deterministic, so built once per process
def terrain(name: str) -> Terrain:
    """A terrain of TERRAINS by name (or "plane": the reference fixtures' infinite plane, no spawn drop)."""
    if name == "flat":
        return _field(name, flat_heights(), STRIP_HALF_WIDTH, FLAT_HALF_LENGTH, FLAT_ELEVATION)
    if name == "hills":
        return _field(name, hills_heights(), STRIP_HALF_WIDTH, PROFILE_HALF_LENGTH, PROFILE_ELEVATION)
    if name == "steps":
        return _field(name, steps_heights(), STRIP_HALF_WIDTH, PROFILE_HALF_LENGTH, PROFILE_ELEVATION)
    if name == "rugged":
        return _field(name, rugged_heights(), RUGGED_SIZE[0], RUGGED_SIZE[1],
                      RUGGED_RUGGEDNESS + RUGGED_CURVINESS)
    if name == "plane":
        return Terrain(name, None, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), spawn_height=0.0)
    raise ValueError(f"unknown terrain {name!r}; expected one of {TERRAINS + ('plane',)}")


def _floats(values) -> str:
    """An MJCF attribute's numbers, each exactly (repr)."""
    return " ".join(repr(float(v)) for v in np.ravel(values))


def terrain_mjcf(ground: Terrain) -> tuple[str, str]:
    """(asset, worldbody) MJCF of a terrain. A field's heights are not in the MJCF (MuJoCo 2.3.7 has no
    `elevation` attribute): the compiled model gets them in hfield_data, as the fork writes them."""
    geom = f'name="terrain" pos="{_floats(ground.pos)}" quat="{_floats(SCENE_QUAT)}"'
    if ground.heights is None:
        return "", f'<geom {geom} type="plane" size="{_floats(ground.size)}"/>'
    nrow, ncol = ground.heights.shape
    return (f'<hfield name="terrain" nrow="{nrow}" ncol="{ncol}" size="{_floats(ground.size)}"/>',
            f'<geom {geom} type="hfield" hfield="terrain"/>')


def world_y_of_rows(ground: Terrain) -> np.ndarray:
    """World y (m) of each row of a field's grid: row r lies at local y = −Y + 2Y·r/(nrow − 1), and the
    180° yaw puts local y at world y = pos.y − local y."""
    half_length = ground.size[1]
    local = -half_length + 2.0 * half_length * np.arange(ground.heights.shape[0]) / (ground.heights.shape[0] - 1)
    return ground.pos[1] - local


def world_x_of_columns(ground: Terrain) -> np.ndarray:
    """World x (m) of each column of a field's grid (the 180° yaw: world x = pos.x − local x)."""
    half_width = ground.size[0]
    local = -half_width + 2.0 * half_width * np.arange(ground.heights.shape[1]) / (ground.heights.shape[1] - 1)
    return ground.pos[0] - local




if __name__ == "__main__":  # run by mistake: say what to run instead (exit 2, as for any misuse)
    import sys
    print("terrains.py is a module of the package, not a command: "
          "run python reproduce.py (or analysis.py, bench.py, locomotion.py; each with --help)", file=sys.stderr)
    sys.exit(2)
