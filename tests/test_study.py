"""The bag validation and sensitivity studies write their reports and figures."""
import os

import numpy as np
import pytest

from crashdae.app.study import bag_validation


def test_bag_study_writes_report_and_figures(tmp_path):
    report = bag_validation.run(tmp_path, progress=False)
    text = report.read_text()
    for table in ("Table 2", "Table 3", "Table 4"):
        assert table in text
    for png in ("nieboer_exp.png", "nieboer_fe.png", "force_displacement.png"):
        assert (tmp_path / png).stat().st_size > 10_000
        assert png in text
    assert (tmp_path / "design1" / "history.csv").exists()


def test_sensitivity_study_parts_smoke(tmp_path):
    """The sensitivity study's parts on tiny sizes: local table, sweeps, Morris and
    Sobol through SALib, the conclusions; the full study is `crashdae study sensitivity`."""
    from crashdae.app.study import sensitivity as st
    rows = st.local_table(tests=(1,), representations=("gas",))
    assert {r["airbags"] for r in rows} == {"design1", "design2", "design3"}
    assert all(r["pilot_elasticity"] is None or np.isfinite(r["pilot_elasticity"]) for r in rows)
    hp = st.height_pressure(tmp_path, 2, [0.5, 0.75], [10.0, 4000.0], progress=False)
    assert hp["grid"].shape == (2, 2) and np.all(np.isfinite(hp["grid"]))
    assert hp["height_peak"][1] < hp["height_peak"][0]           # a taller bag: lower peak
    st.plot_height_pressure(hp, tmp_path / "hp.png")
    mo = st.morris(tmp_path, 2, trajectories=2, progress=False)
    so = st.sobol(tmp_path, 2, base_samples=2, progress=False)
    assert mo["runs"] == 12 and so["runs"] == 14 and len(so["ST"]) == 5
    lines = st.conclusions(rows, mo, so)
    assert any("Bag height matters most" in line for line in lines)
    assert (tmp_path / "hp.png").stat().st_size > 1000


def test_occupant_study_parts_smoke(tmp_path, monkeypatch):
    """The occupant study on the first 60 ms of test 1 without airbags, rigid and
    stroking: its checks of the DRI against the exact solution, the tables, the claim,
    the figures; the full study is `crashdae study occupant`."""
    from pathlib import Path
    from crashdae.app.study import occupant as st
    test1 = Path(st.MODELS / "scenarios" / "test1.toml").read_text()
    short = tmp_path / "test1_60ms.toml"
    short.write_text("\n".join("t_end_s = 0.06" if line.startswith("t_end_s") else line
                               for line in test1.splitlines()))
    monkeypatch.setitem(st.SCENARIOS, "test 1", str(short))
    results = {}
    for seats in st.SEATS:
        res = st.run_one(("test 1", "none", seats))
        results[res["key"]] = res
    checks = st.dri_checks()
    assert all(abs(c["dev"]) <= st.DRI_CHECK_BOUND for c in checks)
    figures = [st._plot_criteria(tmp_path, results, "test 1"),
               st._plot_histories(tmp_path, results, "test 1", "none")]
    text = st.report(results, checks, figures, 1.0)
    rigid = results[("test 1", "none", "rigid")]["summary"]["occupants"]["pilot"]
    assert f"{rigid['dri']:.1f} **F**" in text            # a rigid seat at 11 m/s fails
    assert "BOTTOMED" in text and "rigid seats, without airbags" in text
    assert all(f.stat().st_size > 10_000 and f.name in text for f in figures)


def test_landing_study_quick_writes_maps_and_inflation(tmp_path):
    """`crashdae study landing --quick`: a 2 x 2 vent map of design 1 with its figure, and
    the inflation of design 1, whose simulated gas mass matches the closed-form energy
    balance within 1e-3 (what the balance leaves out, the fabric's stretch work, is 4e-5
    of the enthalpy; the slack-fabric smoothing 1e-7)."""
    from crashdae.app.study import landing
    report = landing.run(tmp_path, quick=True, progress=False, jobs=1).read_text()
    assert "### design1, 1000 kg at 10 m/s" in report and (tmp_path / "vent_map_paper_design1.png").is_file()
    row = landing.inflation_row(("design1", 0.1))
    assert row["mass_kg"] == pytest.approx(row["estimate_kg"], rel=1e-3)
    assert row["gauge_Pa"] == pytest.approx(4000.0, abs=1.0) and row["fill"] == pytest.approx(1.0, abs=1e-6)
    assert f"| design1 | 0.1 | {row['mass_kg']:.3f} |" in report


def test_the_paper_study_compiles_each_structure_once():
    """The crash runs' six structures (gear up/down x none/springs/gas bags), one spec of
    each, so that the pool builds every library once, side by side."""
    from crashdae import crash
    from crashdae.app.study import paper
    specs = [(*s, "native") for s in paper.matrix_specs() + paper.check_specs()]
    chosen = paper._one_per_structure(specs)
    key = lambda s: crash.load(paper.AIRCRAFT, s[0][0], s[0][1],
                               s[0][2] if s[0][2] != "none" else "gas", s[1]).structure_key()
    assert len(chosen) == 6
    assert {key(s) for s in chosen} == {key(s) for s in specs}



def test_the_paper_studys_figures_are_drawn_side_by_side_as_in_one_process(tmp_path):
    """The report's eight figures (paper._figures) drawn by two forked processes: every one
    the report links, each byte for byte the figure drawn in this process.  Synthetic
    histories stand in for the 26 crash runs (the figures read nothing else)."""
    from crashdae.app.study import paper
    t = np.linspace(0.0, 0.25, 400)
    hist = {"t": t, **{name: np.sin(40 * t + k) for k, name in enumerate(paper.HISTORY)}}
    results = {paper._key(test, design, "none" if design == "none" else rep): {"hist": hist}
               for test in (1, 2, 3) for design in paper.DESIGNS
               for rep in paper.REPRESENTATIONS}
    paper._draw_figures(tmp_path, results, jobs=2)
    linked = {paper._history_figure(test, rep) for test in (1, 2, 3)
              for rep in paper.REPRESENTATIONS} | {paper._loads_figure(rep)
                                                   for rep in paper.REPRESENTATIONS}
    assert {p.name for p in tmp_path.glob("*.png")} == linked
    alone = tmp_path / "alone"
    alone.mkdir()
    name = paper._plot_loads(alone, results, "gas")
    assert (alone / name).read_bytes() == (tmp_path / name).read_bytes()
    assert not paper._TO_DRAW              # nothing kept for a later fork


def test_a_part_run_beside_gives_its_result_or_raises_its_error():
    """pool.beside (the paper study's bag validation beside its crash runs): the job's
    return value from the forked process, and its exception raised in the caller."""
    from crashdae.app.study.pool import beside
    assert beside(os.getpid)() != os.getpid()
    assert beside(divmod, 7, 2)() == (3, 1)
    with pytest.raises(ValueError):
        beside(int, "not a number")()

def test_export_study_quick_plans_the_fixed_step_for_the_bags_only():
    """The export study's plan (its runs take 12 min: `crashdae study export`): every
    case loads, and --quick keeps the fixed-step comparison for the single bags only."""
    from crashdae.app.study import export
    kinds = [case.kind for case in export.CASES]
    assert kinds == ["bag"] * 3 + ["eh101"] * 9
    assert [fixed for _, fixed in export.plan(quick=True)] == [True] * 3 + [False] * 9
    assert all(fixed for _, fixed in export.plan(quick=False))
