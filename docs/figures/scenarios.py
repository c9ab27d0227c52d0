"""The four scenarios' pictures in docs/environment.md: ``python docs/figures/scenarios.py``.

Each panel is a 32 x 32 episode of its scenario (seed 1) after 90 steps of a fire left
alone: the one bulldozer is parked in the top-left corner, pushing against the border.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from ffire_marl import FireConfig, FireCore
from ffire_marl.config import SCENARIOS
from ffire_marl.render import rgb_array

HERE = Path(__file__).parent
STEPS, CELL_PX, LABEL_PX = 90, 8, 14


def panel(name: str) -> Image.Image:
    core = FireCore(FireConfig.from_scenario(name, grid_size=32), num_envs=1, seed=1)
    core.reset(starts=np.zeros((1, 1, 2), np.int64))
    for _ in range(STEPS):
        if core.done[0]:
            break
        core.step(np.zeros((1, 1), np.int64))  # north, into the border: it stays put
    picture = Image.fromarray(rgb_array(core, 0, cell_px=CELL_PX))
    out = Image.new("RGB", (picture.width, picture.height + LABEL_PX), "white")
    out.paste(picture, (0, LABEL_PX))
    ImageDraw.Draw(out).text((2, 1), name, fill="black")
    return out


def main() -> None:
    panels = [panel(name) for name in SCENARIOS]
    w, h = panels[0].size
    sheet = Image.new("RGB", (len(panels) * (w + 4) - 4, h), "white")
    for i, p in enumerate(panels):
        sheet.paste(p, (i * (w + 4), 0))
    sheet.save(HERE / "scenarios.png")
    print(f"wrote {HERE / 'scenarios.png'}")


if __name__ == "__main__":
    main()
