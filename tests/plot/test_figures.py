"""The figures (allocator/plot/figures.py): written without error for one and several
runs; what each says (the slip clip, every wheel, log-scale error, shared scales) read
from the drawn figure; the path-frame error and the shared-scale rule by hand."""

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from allocator.plot import figures
from tests.helpers.records import slipping_record

PNG = b"\x89PNG\r\n\x1a\n"


def _keeping(kept):
    """A stand-in for ``figures._save`` that keeps each figure and its texts (laid out
    as in the PNG) by file name in ``kept``, then saves it."""
    save = figures._save

    def keep(fig, path):
        fig.canvas.draw()
        texts = [t.get_text() for ax in fig.axes for t in (ax.title, *ax.texts)]
        kept[path.name], kept[path.name + ":texts"] = fig, [fig.get_suptitle(), *texts]
        return save(fig, path)

    return keep


def _records():
    return [
        slipping_record("naive", wheel=1, error=0.3),  # 30 cm: far off the others
        slipping_record("pinv", wheel=3, error=1e-3),
        slipping_record("qp", wheel=3, error=2e-3),
    ]


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    """``write_figures`` of three runs, drawn once: the paths and the kept figures."""
    kept = {}
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(figures, "_save", _keeping(kept))
        kept["paths"] = figures.write_figures(
            _records(), tmp_path_factory.mktemp("figures"), "test", slip_max=10.0
        )
    return kept


def test_the_figures_are_written_for_several_runs(drawn):
    paths = drawn["paths"]
    assert [p.name for p in paths] == ["path.png", "slip.png", "error.png"]
    for path in paths:
        assert path.read_bytes()[:8] == PNG and path.stat().st_size > 10_000


def test_slip_png_shows_every_wheel_of_every_mode_and_states_the_clip(drawn):
    records = _records()
    fig, texts = drawn["slip.png"], drawn["slip.png:texts"]
    assert "clips at ±10" in texts[0]
    panels = fig.axes
    assert len(panels) == len(records) * 4
    assert len({p.get_ylim() for p in panels}) == 1  # one y-scale for every panel
    assert {p.get_yscale() for p in panels} == {"symlog"}
    wheel_3_of_qp = next(t for t in texts if t.startswith("qp, wheel 3"))
    assert "max 10" in wheel_3_of_qp and "at clip" in wheel_3_of_qp
    wheel_1_of_qp = next(t for t in texts if t.startswith("qp, wheel 1"))
    assert "at clip" not in wheel_1_of_qp
    assert any(line.get_ydata()[0] == 10.0 for line in panels[0].lines)  # the clip line


def test_error_png_is_log_scale(drawn):
    error_axes = drawn["error.png"].axes
    assert error_axes[0].get_yscale() == "log"
    labels = [t.get_text() for t in error_axes[0].get_legend().get_texts()]
    assert labels[1] == "pinv (mean 0.100 cm)" and labels[2] == "qp (mean 0.200 cm)"


def test_path_png_shares_a_scale_except_for_an_outlier(drawn):
    _whole, naive, pinv, qp = drawn["path.png"].axes
    assert pinv.get_ylim() == qp.get_ylim() and 1.9 < pinv.get_ylim()[1] < 2.2  # [mm]: qp 2 mm
    assert naive.get_ylim()[1] > 250  # [mm]: its own scale, said in its title
    assert "own y-scale" in naive.get_title() and "own y-scale" not in qp.get_title()


def test_wheel_slip_png_for_a_run_with_and_without_a_slipping_wheel(tmp_path, monkeypatch):
    kept = {}
    monkeypatch.setattr(figures, "_save", _keeping(kept))
    path = figures.write_wheel_slip(slipping_record(wheel=3), tmp_path, "test", slip_max=10.0)
    assert path.name == "wheel_slip.png" and path.read_bytes()[:8] == PNG
    assert any("clips at 10" in t for t in kept["wheel_slip.png:texts"])
    legend = [t.get_text() for t in kept["wheel_slip.png"].axes[-1].get_legend().get_texts()]
    assert legend[3].startswith("wheel 3 (20.") and legend[1] == "wheel 1 (0.0 % of periods)"
    calm = slipping_record(wheel=2)
    calm.slip[:] = 0.0
    calm.contact_slip = None  # no truth of the contact
    figures.write_wheel_slip(calm, tmp_path, "calm")


def test_path_frame_error_along_and_across_the_direction_of_travel():
    desired = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 2.0], [0.0, 2.0]])  # north, then still
    actual = desired + np.array([[1.0, 0.5], [1.0, 0.5], [-1.0, 0.0], [0.0, -2.0]])
    # travel along +y: along = dy, across (left +) = -dx; standing still keeps north
    np.testing.assert_allclose(
        figures.path_frame_error(desired, actual),
        [[0.5, -1.0], [0.5, -1.0], [0.0, 1.0], [-2.0, 0.0]],
    )
    still = np.zeros((2, 3))
    np.testing.assert_array_equal(
        figures.path_frame_error(still, still + np.array([0.0, 3.0, 0.0])), [[0.0, 3.0], [0.0, 3.0]]
    )


def test_shared_scale_groups():
    assert figures.shared_scale_groups([550.0, 11.0, 10.0, 10.5]) == [False, True, True, True]
    assert figures.shared_scale_groups([1.0, 2.0, 5.0]) == [True] * 3
    # the 10 s paper run: naive 24.5 mm, pd 4.7, pinv and qp 0.5: pd, pinv, qp compared
    assert figures.shared_scale_groups([24.5, 4.7, 0.5, 0.55]) == [False, True, True, True]
    assert figures.shared_scale_groups([100.0, 1.0]) == [False, True]  # a tie: the smaller
    assert figures.shared_scale_groups([0.0, 0.0, 3.0]) == [True, True, False]
    assert figures.shared_scale_groups([]) == []
