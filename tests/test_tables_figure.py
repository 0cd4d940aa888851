"""The Tables 4.1-4.3 picture: a 2 × 3 grid of panels, c as colour."""

from types import SimpleNamespace

from thesis.tables_figure import draw_tables


def test_the_tables_picture_has_six_panels_and_one_legend_entry_per_c(tmp_path, monkeypatch):
    curves = {"epoch": [0, 100, 200], "train_error": [2.0, 1.5, 1.2], "test_error": [2.1, 1.6, 1.3]}
    groups = [SimpleNamespace(settings={"activation": activation, "lr": c, "grad_threshold": threshold},
                              runs=[SimpleNamespace(curves=curves)] * 2)
              for activation in ("scaled_sigmoid", "linear", "relu") for threshold in (None, 10.0)
              for c in (0.001, 1.0)]
    drawn = []
    from matplotlib.figure import Figure
    savefig = Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: (drawn.append(self), savefig(self, *a, **k)))
    path = draw_tables(groups, tmp_path / "tables.png", "Tables 4.1-4.3")
    assert path.stat().st_size > 10_000
    (figure,) = drawn
    assert len(figure.axes) == 6 and all(len(axis.get_lines()) == 2 for axis in figure.axes)
    assert [text.get_text() for text in figure.legends[0].get_texts()] == ["c = 0.001", "c = 1"]
