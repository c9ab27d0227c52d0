"""Maps of cell kinds, drawn afresh each episode by a named generator (compiled kernels).

Every generator writes the kinds of one environment's grid (``kind_b``, [row, column])
from that environment's random stream, so a map depends only on the env's seed. The
kinds and their values are :data:`ffire_marl.config.KINDS`; ``docs/environment.md``
shows each generator.

* ``uniform`` -- all grass (the paper); draws nothing;
* ``patches`` -- value noise: trees where it is above 0.55, grass elsewhere;
* ``wildland`` -- patches, and lakes (water) where the noise is below 0.12;
* ``river`` -- patches, and a river of water from the top border to the bottom, one
  cell wide, wandering one column left or right per row;
* ``village`` -- patches, a road (rock) across and a road down, houses beside them.

After the fires are placed, :func:`clear_around` turns water, rock and houses within a
start ring's reach of each fire into grass, so that the fire's first cell burns and the
bulldozers' start cells can be entered and dug.
"""

from __future__ import annotations

import numba
import numpy as np

from ffire_marl.config import GRASS_KIND, HOUSE, ROCK, TREES, WATER
from ffire_marl.rng import randbelow, uniform

TERRAIN_CODES = {"uniform": 0, "patches": 1, "wildland": 2, "river": 3, "village": 4}
KERNEL = dict(cache=True, _nrt=False)  # see ffire_marl.rules: the kernels allocate nothing


@numba.njit(inline="always", **KERNEL)
def value_noise(rng, b, noise, lattice):
    """noise[y, x] in [0, 1): random values on a coarse lattice (every ~4 cells),
    interpolated bilinearly."""
    N = noise.shape[0]
    G = N // 4 + 2  # lattice points per axis
    for i in range(G * G):
        lattice[i] = uniform(rng, b)
    step = (G - 1) / N
    for y in range(N):
        gy = y * step
        iy = int(gy)
        fy = gy - iy
        for x in range(N):
            gx = x * step
            ix = int(gx)
            fx = gx - ix
            top = lattice[iy * G + ix] * (1 - fx) + lattice[iy * G + ix + 1] * fx
            low = lattice[(iy + 1) * G + ix] * (1 - fx) + lattice[(iy + 1) * G + ix + 1] * fx
            noise[y, x] = top * (1 - fy) + low * fy


@numba.njit(inline="always", **KERNEL)
def paint_patches(kind_b, noise, lakes):
    N = kind_b.shape[0]
    for y in range(N):
        for x in range(N):
            v = noise[y, x]
            kind_b[y, x] = TREES if v > 0.55 else GRASS_KIND
            if lakes and v < 0.12:
                kind_b[y, x] = WATER


@numba.njit(inline="always", **KERNEL)
def paint_river(rng, b, kind_b):
    N = kind_b.shape[0]
    x = randbelow(rng, b, N)
    for y in range(N):
        kind_b[y, x] = WATER
        x = min(max(x + randbelow(rng, b, 3) - 1, 0), N - 1)


@numba.njit(inline="always", **KERNEL)
def paint_village(rng, b, kind_b):
    N = kind_b.shape[0]
    road_y = randbelow(rng, b, N)
    road_x = randbelow(rng, b, N)
    for i in range(N):
        kind_b[road_y, i] = ROCK
        kind_b[i, road_x] = ROCK
    n_houses = max(3, N * N // 40)
    placed = 0
    for _ in range(50 * n_houses):
        if placed == n_houses:
            break
        x = randbelow(rng, b, N)
        y = randbelow(rng, b, N)
        beside_road = abs(y - road_y) == 1 or abs(x - road_x) == 1
        if beside_road and kind_b[y, x] != ROCK and kind_b[y, x] != HOUSE:
            kind_b[y, x] = HOUSE
            placed += 1


@numba.njit(**KERNEL)
def generate(code, rng, b, kind_b, noise, lattice):
    """Write the map of generator ``code`` (:data:`TERRAIN_CODES`) into ``kind_b``."""
    if code == 0:
        kind_b[:, :] = GRASS_KIND
        return
    value_noise(rng, b, noise, lattice)
    paint_patches(kind_b, noise, code == 2)
    if code == 3:
        paint_river(rng, b, kind_b)
    elif code == 4:
        paint_village(rng, b, kind_b)


@numba.njit(inline="always", **KERNEL)
def clear_around(kind_b, x, y, reach, burnable, traversable):
    """Cells within ``reach`` (Chebyshev) of (x, y) of a kind that cannot burn or cannot
    be entered (``burnable``, ``traversable``: by kind; water, rock, houses) become
    grass."""
    N = kind_b.shape[0]
    for cy in range(max(0, y - reach), min(N, y + reach + 1)):
        for cx in range(max(0, x - reach), min(N, x + reach + 1)):
            k = kind_b[cy, cx]
            if not (burnable[k] and traversable[k]):
                kind_b[cy, cx] = GRASS_KIND


def lattice_size(grid_size: int) -> int:
    """The lattice points :func:`value_noise` needs for an N x N grid."""
    G = grid_size // 4 + 2
    return G * G
