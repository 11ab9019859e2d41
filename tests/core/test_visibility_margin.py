"""The visibility margin is measured to the shadow boundary (issue 10, item 4)."""

from __future__ import annotations

import numpy as np
import pytest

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


@pytest.mark.parametrize("margin", [0.0, 0.1, 0.15, 0.150000001])
def test_a_margin_of_half_a_cell_or_less_is_refused_with_one_line(tmp_path, margin):
    # Measured to the shadow's boundary, a margin of at most half a cell (0.15 m on the paper room's 0.3 m cells)
    # keeps the cells next to shadow among the goals: it would do nothing.
    from core.errors import ViewpointError
    from core.scene import SCENES_DIR, load_scene

    text = (SCENES_DIR / "paper_room.toml").read_text().replace("visibility_margin_m = 0.3",
                                                               f"visibility_margin_m = {margin!r}")
    path = tmp_path / "margin.toml"
    path.write_text(text)
    with pytest.raises(ViewpointError, match="planner.visibility_margin_m: must be more than half a cell") as err:
        load_scene(path)
    assert "\n" not in str(err.value)
    path.write_text(text.replace(f"visibility_margin_m = {margin!r}", "visibility_margin_m = 0.16"))
    assert load_scene(path).planner.visibility_margin == pytest.approx(0.16)
