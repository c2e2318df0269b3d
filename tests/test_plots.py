"""The figures (tvcfdi.plots): residuals in their units over their
thresholds (fixed and adaptive), the samples over them, each bank's verdict
band, the fault windows; the identification fit zoomed with its error.
Checked by their artists (labels, lines, spans), not by pixels."""
from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np
import pytest

import sim_harness as sh
from tvcfdi import plots
from tvcfdi.simulate import fdi_of_log


@pytest.fixture(scope="module")
def faulty():
    scen = {"fault": [{"axis": "pitch", "signal": "power_unit", "type": "bias", "magnitude": 3.0,
                       "start_s": 1.5, "label": "f1_PS"}]}
    log = sh.simulate(experiment="sine", scenario=scen, duration=3.0, seed=1, progress=False)
    return log, fdi_of_log(None, log)


def _labels(ax):
    return [line.get_label() for line in ax.get_lines()]


def test_power_stage_figure_has_units_thresholds_alarms_and_verdicts(faulty):
    log, fdi = faulty
    fig = plots.plot_power_stage(log, "pitch", fdi)
    axs = fig.get_axes()
    assert [a.get_ylabel() for a in axs] == ["current (A)", "r1_PS (A)", "r2_PS (A)", "power_stage\nverdict"]
    r1 = axs[1]
    assert _labels(r1)[:2] == ["r1_PS", "+-adaptive threshold"]
    upper, lower = r1.get_lines()[1], r1.get_lines()[2]
    thr = fdi.threshold_matrix()[:, 0]
    assert np.array_equal(upper.get_ydata(), thr) and np.array_equal(lower.get_ydata(), -thr)
    assert thr.min() == np.float32(0.29) and thr.max() > thr.min()   # the floor 0.29 A, moving above it
    # the fault makes |r1| cross its threshold: the strip that marks it is drawn; before, none
    assert any(c.get_label() == "|r| > threshold" for c in r1.collections)
    # verdict band: an "isolated" span labelled with the fault, the fault window shaded everywhere
    band = axs[-1]
    legend = [t.get_text() for t in band.get_legend().get_texts()]
    assert {"inhibited", "healthy", "isolated"} <= set(legend)
    assert any(t.get_text() == "f1_PS" for t in band.texts)
    for ax in axs:
        assert any(abs(p.get_x() - 1.5) < 1e-9 for p in ax.patches), ax.get_ylabel()
    plt.close(fig)


def test_a_fixed_threshold_is_a_flat_line_and_a_quiet_residual_has_no_alarm_strip(faulty):
    log, fdi = faulty
    fdi.thresholds = [float(np.asarray(t).min()) if i == 3 else t for i, t in enumerate(fdi.thresholds)]
    fig = plots.plot_bank(fdi, "pitch", "mechanical")
    ax = fig.get_axes()[1]                      # r3_MA, its threshold now fixed
    assert ax.get_ylabel() == "r3_MA (m)" and _labels(ax)[1] == "+-threshold"
    assert np.ptp(ax.get_lines()[1].get_ydata()) == 0
    quiet = fig.get_axes()[0]
    assert quiet.get_ylabel() == "r2_MA (rad)"
    assert not any(c.get_label() == "|r| > threshold" for c in quiet.collections)
    plt.close(fig)


def test_run_figures_are_written_for_every_axis(tmp_path, faulty):
    log, fdi = faulty
    paths = plots.write_run_figures(log, tmp_path, fdi)
    assert {p.stem for p in paths} == {"reference", "power_stage_pitch", "power_stage_yaw", "mechanical_pitch",
                                       "mechanical_yaw"}
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_identification_fit_is_zoomed_with_its_error():
    t = np.arange(0, 4, 1e-3)
    y = np.sin(5 * t)
    model = y.copy()
    model[2500] += 0.3                           # the largest error, at 2.5 s
    result = SimpleNamespace(time=t, measured={"i_meas_1": y}, simulated={"i_meas_1": model}, axis="pitch",
                             source="cl.npz", experiment="current_loop", nrmse={"i_meas_1": 0.01})
    fig = plots.plot_identification(result)
    full, zoom, err = fig.get_axes()
    assert full.get_ylabel() == "i_meas_1 (A)" and _labels(full)[:2] == ["measured", "model"]
    lo, hi = zoom.get_xlim()
    assert hi - lo == pytest.approx(plots.ZOOM_S) and lo < 2.5 < hi
    assert err.get_ylabel() == "error i_meas_1 (A)"
    assert np.array_equal(err.get_lines()[0].get_ydata(), y - model)
    plt.close(fig)


def test_fault_windows_come_from_the_annotations():
    meta = {"faults": [{"axis": "pitch", "signal": "beta", "type": "bias", "start_s": 1.0, "stop_s": None},
                       {"axis": "yaw", "signal": "y_a", "type": "drift", "start_s": 9.0, "stop_s": 9.5}]}
    assert plots.fault_windows(meta, 5.0) == [("pitch", 1.0, 5.0, "pitch bias beta")]
