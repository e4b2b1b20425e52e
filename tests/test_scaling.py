"""The synthetic refinements of the scaling study (app/study/scaling.py)."""
import tomllib

import numpy as np
import pytest

from crashdae import cases
from crashdae.app.study import scaling


@pytest.fixture(scope="module")
def shipped():
    return tomllib.loads(scaling.SOURCE.read_text())


@pytest.mark.parametrize("factor", [2, 4])
def test_refinement_keeps_mass_and_puts_new_points_on_their_beams(shipped, factor):
    nodes, beams = scaling.refined_nodes_and_beams(shipped, factor)
    old = shipped["nodes"]
    assert sum(n["mass_kg"] for n in nodes.values()) == pytest.approx(
        sum(n["mass_kg"] for n in old.values()), rel=1e-12)
    kept = {shipped["aircraft"][r] for r in scaling.KEPT_ROLES}
    for name in kept:
        assert nodes[name]["mass_kg"] == old[name]["mass_kg"]
    cut = [b for b in shipped["structure"]["beams"] if not kept & set(b[:2])]
    assert len(beams) == len(shipped["structure"]["beams"]) + (factor - 1) * len(cut)
    assert len(nodes) == len(old) + (factor - 1) * len(cut)
    for a, b, _ in cut:                              # evenly spaced on the old beam
        for k in range(1, factor):
            p = [nodes[f"{a}_{b}_{k}"][axis] for axis in ("x_m", "y_m", "z_m")]
            want = [(1 - k / factor) * old[a][ax] + k / factor * old[b][ax]
                    for ax in ("x_m", "y_m", "z_m")]
            np.testing.assert_allclose(p, want, rtol=0, atol=1e-12)


def test_a_refined_file_loads_as_a_bigger_model(tmp_path):
    path = tmp_path / "eh101_x2.toml"
    path.write_text(scaling.refined_file(scaling.SOURCE.read_text(), 2))
    refined = cases.load(path, scaling.OPTIONS)
    base = cases.load(scaling.SOURCE, scaling.OPTIONS)
    assert len(refined.node_names()) == 105 and len(base.node_names()) == 40
    # six states (u, w, theta and their rates) per new mass point, nothing else new
    assert refined.model().nx == base.model().nx + 6 * (105 - 40)
