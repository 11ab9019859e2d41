"""The visibility margin is measured to the shadow boundary (issue 10, item 4)."""

from __future__ import annotations

import numpy as np

from core.objectives import visibility_constraints


def _constraints(margin: float, resolution: float = 0.3):
    """A 10 x 10 map whose right half (columns 5 on) is in shadow; no obstacles, no keep-out disc."""
    visible = np.ones((10, 10), dtype=bool)
    visible[:, 5:] = False
    free = np.zeros((10, 10), dtype=bool)
    return visibility_constraints(free, visible, free, margin, resolution)


def test_a_one_cell_margin_excludes_the_cells_next_to_shadow():
    goals = _constraints(0.3).goal_cells
    # Column 4's centres are 0.15 m from the shadow's edge (0.3 m from column 5's centres): inside the margin.
    assert not goals[:, 4].any()
    assert goals[:, 3].all() and goals[:, :4].all()  # 0.45 m from the edge and more


def test_a_larger_margin_excludes_more():
    assert _constraints(0.5).goal_cells[:, :3].all() and not _constraints(0.5).goal_cells[:, 3:].any()
