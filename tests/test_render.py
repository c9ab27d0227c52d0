"""ffire_marl.render: images, text, GIFs and the pygame window (headless)."""

from __future__ import annotations

import os
import sys

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import numpy as np
import pytest

from ffire_marl import FireConfig, FireCore, ForestFireEnv, forest_fire_v0, render
from ffire_marl.core import BURNING, BURNT, DUG, GRASS

M = 5
PX = 8


def make_core(**cfg):
    core = FireCore(FireConfig(**cfg), num_envs=2, seed=0)
    return core


def colour_at(img, x, y, px=PX):
    return tuple(int(v) for v in img[y * px + px // 2, x * px + px // 2])


def test_rgb_array_colours_at_known_cells():
    core = make_core(n_bulldozers=2)
    starts = np.array([[[M + 1, M], [1, 1]], [[0, 0], [9, 9]]])
    core.reset(starts=starts)
    core.step(np.array([[1, 2], [1, 1]]))  # env 0: b0 south, b1 east
    img = render.rgb_array(core, 0, cell_px=PX)
    assert img.shape == (10 * PX, 10 * PX, 3) and img.dtype == np.uint8
    assert colour_at(img, M, M) == render.BURNING_RGB
    assert colour_at(img, M + 1, M + 1) == render.BULLDOZER_RGB   # b0 now here
    assert colour_at(img, M + 1, M) == render.DUG_RGB             # where b0 started
    assert colour_at(img, 2, 1) == render.BULLDOZER_RGB
    assert colour_at(img, 1, 1) == render.DUG_RGB
    assert colour_at(img, 8, 3) == render.GRASS_RGB
    # every pixel is one of the palette colours, and the picture follows core.cell
    palette = {render.GRASS_RGB: GRASS, render.BURNING_RGB: BURNING, render.BURNT_RGB: BURNT,
               render.DUG_RGB: DUG}
    for y in range(10):
        for x in range(10):
            c = colour_at(img, x, y)
            if c != render.BULLDOZER_RGB:
                assert palette[c] == core.cell[0, y, x]
    # the other env of the batch is drawn from its own state
    img1 = render.rgb_array(core, 1, cell_px=PX)
    assert colour_at(img1, 0, 1) == render.BULLDOZER_RGB and colour_at(img1, 0, 0) == render.DUG_RGB


def test_burnt_cells_black_and_dead_bulldozers_not_drawn():
    core = FireCore(FireConfig(fuel=1, n_bulldozers=2), num_envs=1)
    core.reset(starts=np.array([[[M + 1, M], [1, 1]]]))
    core.step(np.array([[3, 0]]))  # b0 walks into the fire and dies; the fire burns out
    assert not core.alive[0, 0]
    img = render.rgb_array(core, 0, cell_px=PX)
    assert colour_at(img, M, M) == render.BURNT_RGB
    assert (img == np.array(render.BULLDOZER_RGB, np.uint8)).all(axis=2).sum() == PX * PX  # only b1


def test_rgb_array_cell_px_and_grid_lines():
    core = make_core(grid_size=7)
    core.reset()
    assert render.rgb_array(core, 0, cell_px=1).shape == (7, 7, 3)
    assert render.rgb_array(core).shape == (7 * render.DEFAULT_CELL_PX,) * 2 + (3,)
    lined = render.rgb_array(core, 0, cell_px=PX, grid_lines=True)
    plain = render.rgb_array(core, 0, cell_px=PX)
    assert (lined[PX - 1] <= plain[PX - 1]).all() and (lined[PX - 1] < plain[PX - 1]).any()
    assert (lined[PX // 2, PX // 2] == plain[PX // 2, PX // 2]).all()
    with pytest.raises(ValueError, match="cell_px"):
        render.rgb_array(core, 0, cell_px=0)
    with pytest.raises(ValueError, match="b must"):
        render.rgb_array(core, 2)
    with pytest.raises(TypeError, match="FireCore"):
        render.rgb_array(np.zeros((3, 3)))


def test_ansi_matches_state():
    core = make_core(n_bulldozers=2)
    core.reset(starts=np.array([[[M + 1, M], [0, 0]], [[1, 1], [2, 2]]]))
    core.step(np.array([[1, 2], [0, 0]]))
    text = render.ansi(core, 0)
    rows = text.split("\n")
    assert len(rows) == 10 and all(len(r) == 10 for r in rows)
    chars = {GRASS: "+", BURNING: "@", BURNT: "#", DUG: "="}
    bulldozers = {tuple(p) for p, a in zip(core.pos[0].tolist(), core.alive[0]) if a}
    for y in range(10):
        for x in range(10):
            want = "B" if (x, y) in bulldozers else chars[int(core.cell[0, y, x])]
            assert rows[y][x] == want
    assert rows[M][M] == "@" and rows[M][M + 1] == "=" and rows[M + 1][M + 1] == "B"
    assert rows[0][:2] == "=B"
    assert text.count("+") == int(core.n_undamaged[0])


def test_save_gif_readable(tmp_path):
    from PIL import Image

    env = forest_fire_v0.parallel_env(render_mode="rgb_array")
    env.reset(seed=2, options={"starts": {"bulldozer_0": (2, 2)}})
    frames = [env.render()]
    for a in (1, 1, 2, 2, 0):
        env.step({"bulldozer_0": a})
        frames.append(env.render())
    path = render.save_gif(frames, tmp_path / "episode.gif", fps=4)
    assert os.path.exists(path)
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.size == (frames[0].shape[1], frames[0].shape[0])
        assert im.n_frames == len(frames)  # all frames differ
        im.seek(0)
        first = np.asarray(im.convert("RGB"))
    np.testing.assert_array_equal(first, frames[0])
    with pytest.raises(ValueError, match="frame"):
        render.save_gif([], tmp_path / "empty.gif")
    with pytest.raises(ValueError, match="frames\\[0\\]"):
        render.save_gif([np.zeros((4, 4), np.uint8)], tmp_path / "bad.gif")


def test_human_renderer_headless():
    pytest.importorskip("pygame")
    core = make_core()
    core.reset()
    r = render.HumanRenderer(cell_px=10, fps=0)
    assert not r.is_open
    for _ in range(3):
        r.render(core, 1)
        core.step(np.array([0, 1]))
    assert r.is_open
    r.close()
    assert not r.is_open
    r.close()  # idempotent


def test_envs_render_modes():
    pytest.importorskip("pygame")
    par = forest_fire_v0.parallel_env(render_mode="human")
    par.reset(seed=0)
    assert par.render() is None
    par.step({"bulldozer_0": 0})
    par.close()
    gym_env = ForestFireEnv(render_mode="human")
    gym_env.reset(seed=0)
    gym_env.step(0)
    gym_env.close()
    for mode, fn in (("rgb_array", render.rgb_array), ("ansi", render.ansi)):
        par = forest_fire_v0.parallel_env(render_mode=mode)
        par.reset(seed=1)
        g = ForestFireEnv(render_mode=mode)
        g.reset(seed=1)
        np.testing.assert_array_equal(par.render(), fn(par.core, 0))
        np.testing.assert_array_equal(g.render(), par.render())  # same seed, same start
    with pytest.warns(UserWarning, match="render mode"):
        assert forest_fire_v0.parallel_env().render() is None


def test_missing_pygame_message(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # makes `import pygame` fail
    core = make_core()
    core.reset()
    with pytest.raises(ImportError, match=r"ffire_marl\[human\]"):
        render.HumanRenderer().render(core)
