"""Drawing a :class:`~ffire_marl.core.FireCore` environment: one implementation for every adapter.

Everything here reads the core's public state (``cell``, ``kind``, ``pos``, ``alive``)
of one environment ``b`` of the batch and never changes it. A drawing shows the truth:
a bulldozer hidden from the observations is drawn.

* :func:`rgb_array` -- a ``uint8`` image ``(N * cell_px, N * cell_px, 3)`` in the paper's
  colours (Fig. 1): grass green, dug cells brown, burning cells red, burnt cells black,
  bulldozers white (dead bulldozers are not drawn); and trees dark green, houses
  ochre, water blue, rock grey.
* :func:`ansi` -- one character per cell, rows separated by ``"\\n"``::

      +   grass (the paper's burnable cell)
      T   trees
      H   a house
      ~   water
      ^   rock or road
      @   burning
      #   burnt (dead)
      =   dug (fire line)
      B   a living bulldozer (drawn over the cell it stands on)

* :class:`HumanRenderer` -- a pygame window (optional extra ``ffire_marl[human]``;
  pygame is imported only when a window is opened; headless tests use
  ``SDL_VIDEODRIVER=dummy``).
* :class:`ModeRenderer` -- the ``render()`` of every adapter, by render mode.
* :func:`save_gif` -- frames from :func:`rgb_array` to an animated GIF with Pillow
  (optional, imported when a GIF is written).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence

import numpy as np

from ffire_marl.config import HOUSE, ROCK, TREES, WATER
from ffire_marl.core import BLOCKED, BURNING, BURNT, DUG, GRASS, FireCore

#: RGB colour per cell code (index = code), as in the paper's Fig. 1.
GRASS_RGB = (34, 139, 34)
BURNING_RGB = (220, 30, 30)
BURNT_RGB = (0, 0, 0)
DUG_RGB = (139, 90, 43)
BULLDOZER_RGB = (255, 255, 255)

_PALETTE = np.zeros((8, 3), np.uint8)
_PALETTE[GRASS] = GRASS_RGB
_PALETTE[BURNING] = BURNING_RGB
_PALETTE[BURNT] = BURNT_RGB
_PALETTE[DUG] = DUG_RGB

_CHARS = np.full(8, "?", dtype="<U1")
_CHARS[GRASS] = "+"
_CHARS[BURNING] = "@"
_CHARS[BURNT] = "#"
_CHARS[DUG] = "="
BULLDOZER_CHAR = "B"

# a cell that can burn (GRASS) or never does (BLOCKED) is drawn by its kind
KIND_RGB = {TREES: (0, 90, 20), HOUSE: (205, 150, 50), WATER: (40, 90, 200),
            ROCK: (128, 128, 128)}
KIND_CHARS = {TREES: "T", HOUSE: "H", WATER: "~", ROCK: "^"}


def _by_kind(core: FireCore, b: int, table: dict) -> list[tuple[np.ndarray, object]]:
    """(mask, value) for every kind of ``table`` the cells of env b show."""
    shown = (core.cell[b] == GRASS) | (core.cell[b] == BLOCKED)
    return [(shown & (core.kind[b] == k), v) for k, v in table.items()]


DEFAULT_CELL_PX = 32


def _check_index(core: FireCore, b: int) -> int:
    if not isinstance(core, FireCore):
        raise TypeError(f"core must be a FireCore, got {type(core).__name__}")
    if not isinstance(b, (int, np.integer)) or not 0 <= b < core.num_envs:
        raise ValueError(f"b must be an env index in 0..{core.num_envs - 1}, got {b!r}")
    return int(b)


def _cell_colours(core: FireCore, b: int) -> np.ndarray:
    """(N, N, 3) uint8: one colour per cell, living bulldozers white."""
    img = _PALETTE[core.cell[b]]
    for mask, rgb in _by_kind(core, b, KIND_RGB):
        img[mask] = rgb
    alive = core.alive[b]
    if alive.any():
        p = core.pos[b][alive]
        img[p[:, 1], p[:, 0]] = BULLDOZER_RGB
    return img


def rgb_array(core: FireCore, b: int = 0, cell_px: int = DEFAULT_CELL_PX,
              grid_lines: bool = False) -> np.ndarray:
    """Image of env ``b`` of ``core``: ``uint8`` array ``(N * cell_px, N * cell_px, 3)``.

    Cell ``(x, y)`` (column, row) covers pixels ``[y*cell_px:(y+1)*cell_px,
    x*cell_px:(x+1)*cell_px]``. ``grid_lines`` darkens the last pixel row/column of
    every cell (needs ``cell_px >= 3``).
    """
    b = _check_index(core, b)
    if not isinstance(cell_px, (int, np.integer)) or cell_px < 1:
        raise ValueError(f"cell_px must be an integer >= 1, got {cell_px!r}")
    img = _cell_colours(core, b)
    if cell_px > 1:
        img = np.repeat(np.repeat(img, cell_px, axis=0), cell_px, axis=1)
    if grid_lines and cell_px >= 3:
        img[cell_px - 1::cell_px, :] //= 2
        img[:, cell_px - 1::cell_px] //= 2
    return np.ascontiguousarray(img)


def ansi(core: FireCore, b: int = 0) -> str:
    """Env ``b`` of ``core`` as text: N lines of N characters (legend in the module docstring)."""
    b = _check_index(core, b)
    chars = _CHARS[core.cell[b]]
    for mask, ch in _by_kind(core, b, KIND_CHARS):
        chars[mask] = ch
    alive = core.alive[b]
    for k in np.flatnonzero(alive):
        x, y = core.pos[b, k]
        chars[y, x] = BULLDOZER_CHAR
    return "\n".join("".join(row) for row in chars)


class HumanRenderer:
    """A pygame window showing one environment of a core; call :meth:`render` per frame.

    pygame is an optional dependency (``pip install 'ffire_marl[human]'``); it is
    imported when the first frame is drawn. ``fps`` caps the frame rate (0 = no cap).
    """

    def __init__(self, cell_px: int = 48, fps: float = 10, caption: str = "forest_fire_v0"):
        self.cell_px = int(cell_px)
        self.fps = fps
        self.caption = caption
        self._pygame = None
        self._window = None
        self._clock = None
        self._size: tuple[int, int] | None = None

    @staticmethod
    def _import_pygame():
        try:
            import pygame  # noqa: PLC0415 (optional dependency, imported lazily)
        except ImportError as e:  # pragma: no cover - depends on the installation
            raise ImportError(
                "render_mode='human' needs pygame, an optional dependency: "
                "pip install 'ffire_marl[human]' (or pip install pygame)"
            ) from e
        return pygame

    def render(self, core: FireCore, b: int = 0) -> None:
        frame = rgb_array(core, b, self.cell_px, grid_lines=True)
        pg = self._pygame
        if pg is None:
            pg = self._pygame = self._import_pygame()
        size = (frame.shape[1], frame.shape[0])
        if self._window is None or self._size != size:
            pg.init()
            pg.display.init()
            pg.display.set_caption(self.caption)
            self._window = pg.display.set_mode(size)
            self._clock = pg.time.Clock()
            self._size = size
        surface = pg.surfarray.make_surface(frame.swapaxes(0, 1))
        self._window.blit(surface, (0, 0))
        pg.event.pump()
        pg.display.flip()
        if self.fps:
            self._clock.tick(self.fps)

    @property
    def is_open(self) -> bool:
        return self._window is not None

    def close(self) -> None:
        if self._window is not None and self._pygame is not None:
            self._pygame.display.quit()
            self._pygame.quit()
        self._window = None
        self._clock = None
        self._size = None


class ModeRenderer:
    """The ``render()`` of every adapter: environment ``b`` of a core in one render mode.

    ``"rgb_array"`` returns a frame, ``"ansi"`` a string, ``"human"`` draws into a pygame
    window (opened on the first frame) and returns None; with no render mode it warns, as
    Gymnasium and PettingZoo do, and returns None. ``hint`` is the constructor call the
    warning suggests.
    """

    def __init__(self, mode: str | None, *, fps: float, caption: str, hint: str):
        self.mode, self.fps, self.caption, self.hint = mode, fps, caption, hint
        self._window: HumanRenderer | None = None

    def __call__(self, core: FireCore, b: int = 0):
        if self.mode is None:
            import gymnasium  # noqa: PLC0415

            gymnasium.logger.warn("You are calling render method without specifying any "
                                  f"render mode (e.g. {self.hint}).")
            return None
        if self.mode == "rgb_array":
            return rgb_array(core, b)
        if self.mode == "ansi":
            return ansi(core, b)
        if self._window is None:
            self._window = HumanRenderer(fps=self.fps, caption=self.caption)
        self._window.render(core, b)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None


def save_gif(frames: Iterable[np.ndarray] | Sequence[np.ndarray], path: str | os.PathLike,
             fps: float = 5) -> str:
    """Write RGB frames (``uint8`` H x W x 3, e.g. from :func:`rgb_array`) as a looping GIF.

    Returns the path as a string. Pillow merges identical consecutive frames into one
    longer frame, so the file may hold fewer frames than given.
    """
    try:
        from PIL import Image  # noqa: PLC0415 (optional dependency, imported lazily)
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise ImportError("save_gif needs Pillow, an optional dependency: pip install pillow "
                          "(or 'ffire_marl[baselines]')") from e

    frames = [np.asarray(f) for f in frames]
    if not frames:
        raise ValueError("frames: need at least one frame")
    for i, f in enumerate(frames):
        if f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8:
            raise ValueError(f"frames[{i}]: expected a uint8 (H, W, 3) array, got {f.dtype} {f.shape}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    images = [Image.fromarray(f) for f in frames]
    path = os.fspath(path)
    images[0].save(path, save_all=True, append_images=images[1:],
                   duration=max(1, int(round(1000.0 / fps))), loop=0)
    return path
