"""The egocentric observation view: the global planes re-centred on each bulldozer
(``docs/environment.md``, "Observation view").

:func:`recentre_kernel` is the one implementation. For a bulldozer at (x, y) and a view
of radius r, view cell (row, col) shows grid cell (row − r + y, col − r + x), so the
bulldozer is always at the centre (r, r). Every plane of the global view is copied where
that cell lies on the grid and is 0 where it does not; the last plane, ``outside``, is 1
exactly there. The centre is the bulldozer's true cell whether it is hidden
(``hide_after_offgrid_move``) or dead (the cell it died in: the core keeps a dead
bulldozer's ``pos``); its ``self`` plane is the global one's, so hidden or dead shows as
a missing self mark.
"""

from __future__ import annotations

import numba

from ffire_marl.rules import KERNEL


@numba.njit(**KERNEL)
def recentre_kernel(planes, pos, radius, out):
    """out[b, k] = planes[b, k] (C, N, N) re-centred on pos[b, k] = (x, y), with the
    outside plane last: out has shape (B, k, C + 1, 2·radius + 1, 2·radius + 1)."""
    B, K, C, N = planes.shape[0], planes.shape[1], planes.shape[2], planes.shape[3]
    V = out.shape[3]
    for b in range(B):
        for k in range(K):
            x0 = pos[b, k, 0] - radius  # the grid column of view column 0
            y0 = pos[b, k, 1] - radius
            for row in range(V):
                y = y0 + row
                for col in range(V):
                    x = x0 + col
                    inside = 0 <= y < N and 0 <= x < N
                    for c in range(C):
                        out[b, k, c, row, col] = planes[b, k, c, y, x] if inside else 0
                    out[b, k, C, row, col] = 0 if inside else 1
