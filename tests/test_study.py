"""The bag validation study writes its report and figures."""
from crashdae.study import bag_validation


def test_bag_study_writes_report_and_figures(tmp_path):
    report = bag_validation.run(tmp_path, progress=False)
    text = report.read_text()
    for table in ("Table 2", "Table 3", "Table 4"):
        assert table in text
    for png in ("nieboer_exp.png", "nieboer_fe.png", "force_displacement.png"):
        assert (tmp_path / png).stat().st_size > 10_000
        assert png in text
    assert (tmp_path / "design1" / "history.csv").exists()
