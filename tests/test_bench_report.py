"""The declarative tables of :mod:`benches._report` and the published figures' sources."""

import pytest

from benches import published

# white-box: the bench harness's table machinery itself (benches has no public API)
from benches._report import At, Column, Each, PathError, Row, TableSpec, lookup, render

DATA = {
    "runs": 4,
    "by_scale": {
        "0.1": {"energy_j": 2e-9, "snr": {"p50": 12.5, "p5": 3.0}},
        "1": {"energy_j": 2e-8, "snr": {"p50": 40.0, "p5": 9.0}},
    },
    "reference_j": 4e-9,
    "quoted_j": [70e-12, 7e-9],
}

SCALES = TableSpec(
    "SNR over {runs} runs",
    (
        Column("scale", "@"),
        Column("energy (nJ)", "energy_j", fmt=lambda e: e * 1e9),
        Column("SNR p50", "snr.p50", fmt=".1f"),
        Column("x reference", ("energy_j", "/reference_j"), fmt=lambda e, r: e / r),
        Column("SNR p1", "snr.p1", missing=None),
    ),
    (Each("by_scale"),),
)


def test_columns_read_each_entry_of_a_nested_dict():
    table = SCALES.render(DATA)
    assert table.title == "SNR over 4 runs"
    assert table.header == ["scale", "energy (nJ)", "SNR p50", "x reference", "SNR p1"]
    # Rows keep values (the writers format them); a format spec gives the cell's text.
    assert table.rows == [["0.1", 2.0, "12.5", 0.5, None], ["1", 20.0, "40.0", 5.0, None]]
    assert table.markdown().splitlines()[-1] == "| 1 | 20 | 40.0 | 5 | — |"


def test_rows_give_their_own_cells_and_read_the_rest_from_the_columns():
    spec = TableSpec(
        "t",
        (Column("quantity"), Column("p50", "snr.p50"), Column("p5", "snr.p5")),
        (
            Row("tuned at {energy_j:.0e} J", base="by_scale.1"),
            Row("quoted (J)", At("/quoted_j.0"), At("quoted_j.1")),
            Row("absent", when="by_scale.10"),
        ),
    )
    assert spec.render(DATA).rows == [["tuned at 2e-08 J", 40.0, 9.0], ["quoted (J)", 7e-11, 7e-9]]
    unlabelled = TableSpec("t", (Column("quantity"), Column("p50", "snr.p50")), (Row(),))
    with pytest.raises(ValueError, match="column 'quantity' has no path"):
        unlabelled.render(DATA)


def test_a_missing_path_is_an_error_naming_the_path_and_the_table():
    broken = {**DATA, "by_scale": {"1": {"energy_j": 1e-9, "snr": {"p5": 1.0}}}}
    with pytest.raises(PathError) as err:
        SCALES.render(broken)
    assert (
        str(err.value) == "table 'SNR over {runs} runs': no value at JSON path 'by_scale.1.snr.p50'"
    )
    assert isinstance(err.value, KeyError)


def test_conditions_leave_out_rows_and_tables():
    spec = TableSpec(
        "{runs} runs",
        (Column("scale", "@"), Column("p5", "snr.p5")),
        (Each("by_scale", where="snr.p5"), Row("quoted", At("/quoted_j.1"), when="quoted_j")),
        when="by_scale",
    )
    assert spec.render(DATA).rows == [["0.1", 3.0], ["1", 9.0], ["quoted", 7e-9]]
    assert render([spec], {"runs": 1}) == []  # no table without its data
    several = Each("by_scale", Row("{@}: p50", At("snr.p50")), Row("{@}: p5", At("snr.p5")))
    rows = TableSpec("t", (Column("what"), Column("SNR")), (several,)).render(DATA).rows
    assert [r[0] for r in rows] == ["0.1: p50", "0.1: p5", "1: p50", "1: p5"]


def test_a_row_cannot_give_more_cells_than_there_are_columns():
    spec = TableSpec("t", (Column("a"),), (Row("x", "y"),))
    with pytest.raises(ValueError, match="2 cells for 1 columns"):
        spec.render(DATA)


def test_lookup_indexes_lists():
    assert lookup(DATA, "quoted_j.1") == 7e-9
    assert lookup(DATA, "by_scale.1.snr.p5") == 9.0


def test_every_published_figure_has_a_unit_and_a_source():
    figures = published.figures()
    assert len(figures) > 10
    constants = {k for k in vars(published) if k.isupper()}
    assert constants == set(figures)  # nothing quoted without its record
    for name, figure in figures.items():
        assert isinstance(figure.unit, str), name
        assert figure.source.startswith(("thesis ", "data sheet")), name
