"""The experiment registry and runner, every paper figure at --tiny, the plot
helpers, and the run / plot / demo subcommands."""


import numpy as np
import pytest
import xarray as xr
from matplotlib.figure import Figure

from granjax import SaveAt, StickyGas, initial_state, simulate, state_from_arrays
from granjax.paper import experiments as ex
from granjax.paper import study
from granjax import plot
from granjax.cli import main
from granjax.paper.commands import run_demo
from granjax.dataset import open_dataset
from granjax.errors import GranjaxError, InputError

PAPER_FIGURES = ("xt", "S3deltas", "mntdel0.001", "r0check", "pmass", "epgp", "opgp", "crho", "dcorr", "cvb",
                 "iia", "latetime")
BEYOND_THE_PAPER = ("smallsigma", "boxlength")
EXPERIMENTS = PAPER_FIGURES + BEYOND_THE_PAPER
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_discover_finds_every_paper_figure_in_paper_order():
    found = ex.discover()
    assert tuple(found) == EXPERIMENTS
    for experiment in found.values():
        assert experiment.summary and experiment.expected_cost
        for mode in ex.MODES:
            assert experiment.config(mode)["mode"] == mode


def test_full_configs_use_the_papers_ring():
    for experiment in ex.discover().values():
        config = experiment.config("full")
        lengths = [config[gas]["length"] for gas in ("sticky", "granular")] if "sticky" in config else [config["length"]]
        assert lengths == [study.PAPER_LENGTH] * len(lengths), experiment.name


def test_select_by_name_stem_or_all():
    found = ex.discover()
    assert [e.name for e in ex.select("all", found)] == list(EXPERIMENTS)
    assert [e.name for e in ex.select("s3deltas", found)] == ["S3deltas"]
    assert [e.name for e in ex.select("mntdel", found)] == ["mntdel0.001"]
    with pytest.raises(InputError, match="no experiment 'nope'"):
        ex.select("nope", found)


def test_experiments_directory_from_environment(tmp_path, monkeypatch, capsys):
    (tmp_path / "mine.py").write_text(
        '"""A toy experiment."""\n'
        "from pathlib import Path\n"
        "TINY = QUICK = FULL = dict(value=1)\n"
        "expected_cost = 'nothing'\n"
        "def run(config, output_dir):\n"
        "    path = Path(output_dir) / f\"{config['mode']}.txt\"\n"
        "    path.write_text(str(config['value']))\n"
        "    return [path]\n")
    (tmp_path / "_helper.py").write_text("raise RuntimeError('helpers are not experiments')\n")
    monkeypatch.setenv(ex.EXPERIMENTS_ENV, str(tmp_path))
    assert main(["run", "mine", "--full", "--output", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "full.txt").read_text() == "1"
    assert "expected cost: nothing" in capsys.readouterr().out
    assert main(["run", "list"]) == 0
    assert "A toy experiment." in capsys.readouterr().out


def test_incomplete_experiment_is_reported(tmp_path, monkeypatch):
    (tmp_path / "broken.py").write_text("QUICK = {}\n")
    with pytest.raises(GranjaxError, match="lacks TINY, FULL, expected_cost, run"):
        ex.discover(tmp_path)
    monkeypatch.setenv(ex.EXPERIMENTS_ENV, str(tmp_path / "missing"))
    assert main(["run", "all", "--tiny"]) == 2


@pytest.fixture(scope="module")
def tiny_gallery(tmp_path_factory):
    """`granjax run all --tiny` once for the whole module."""
    output = tmp_path_factory.mktemp("gallery")
    assert main(["run", "all", "--tiny", "--output", str(output)]) == 0
    return output


EXPECTED_FILES = {
    "xt": ["xt.nc", "xt.png", "xt_crossover.nc", "xt_crossover.png"],
    "S3deltas": ["S3deltas.nc", "S3deltas.png"],
    "mntdel0.001": ["mntdel0.001.nc", "mntdel0.001.png"],
    "r0check": ["r0check.nc", "r0check.png"],
    "opgp": ["opgp_sticky.nc", "opgp_granular.nc", "opgp.png"],
    "latetime": ["latetime.nc", "latetime.png", "latetime_theta.png", "latetime_lengths.png", "latetime_slopes.png"],
    "smallsigma": ["smallsigma.nc", "smallsigma.png", "smallsigma_convergence.nc"],
    "boxlength": ["boxlength.nc", "boxlength.png"],
    **{name: [f"{name}_{gas}.{ext}" for gas in ("sticky", "granular") for ext in ("nc", "png")]
       for name in ("pmass", "epgp", "crho", "dcorr", "cvb", "iia")},
}


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_tiny_run_writes_netcdf_and_png(tiny_gallery, name):
    for filename in EXPECTED_FILES[name]:
        path = tiny_gallery / filename
        assert path.is_file(), filename
        if filename.endswith(".png"):
            assert path.read_bytes()[:8] == PNG_SIGNATURE
        else:
            assert open_dataset(path).data_vars


def test_xt_panels_show_the_densest_window(tiny_gallery):
    xt = ex.discover()["xt"].module
    assert xt.densest_window(np.array([0, 1, 0, 0, 5, 2]), 2) == 4
    assert xt.densest_window(np.array([3, 0, 0, 0, 0, 4]), 2) == 5  # across the wrap
    data = open_dataset(tiny_gallery / "xt.nc")
    first = data["window_first_box"].values
    window, length = int(data.attrs["window_boxes"]), int(data.attrs["length"])
    positions = np.floor(data["position"].isel(realization=0).values).astype(int) % length
    for row in np.nonzero(np.r_[True, np.diff(data.time.values) > 1.5])[0]:  # each panel's first time
        counts = np.bincount(positions[row], minlength=length)
        shown = int(data["box_density"].values[row].sum())
        assert shown == counts[(first[row] + np.arange(window)) % counts.size].sum()
        assert shown == max(np.roll(counts, -s)[:window].sum() for s in range(counts.size))


FITTED = {
    "S3deltas.nc": ("sticky_rho2_exponent", "sticky_rho2_exponent_stderr", "t1_times_delta", "collapse_quality"),
    "mntdel0.001.nc": ("rho2_exponent", "rho2_exponent_stderr", "t1"),
    "r0check.nc": ("t1", "t1_relative_spread", "late_rho2_relative_spread"),
    "pmass_sticky.nc": ("P_rho_exponent", "P_rho_exponent_stderr", "P_rho_exponent_jackknife_stderr"),
    "epgp_granular.nc": ("empty_length_exponent", "empty_length_exponent_stderr",
                         "empty_length_exponent_jackknife_stderr"),
    "opgp_sticky.nc": ("exponential_width",),
    "crho_sticky.nc": ("cusp_theta", "theta"),
    "dcorr_sticky.nc": ("S_rhorho_exponent", "S_rhorho_exponent_stderr", "theta", "theta_stderr",
                        "theta_connected"),
    "cvb_granular.nc": ("f4_amplitude", "f4_rate", "f4_rate_coarsening_length_empty",
                        "f4_amplitude_coarsening_length_mass"),
    "iia_sticky.nc": ("mean_abs_log_deviation",),
    "latetime.nc": ("E_exponent", "O_exponent", "cusp_theta", "cusp_theta_mean", "E_exponent_stderr_per_time",
                    "theta_density_per_time", "theta_occupation_per_time", "theta_velocity_per_time",
                    "theta_occupation_correlation_per_time", "E_exponent_systematic_per_time",
                    "theta_density_raw_per_time", "theta_velocity_raw_per_time", "E_exponent_convergence",
                    "E_exponent_limit", "convergence_rule", "systematic_variants"),
    "xt_crossover.nc": ("t1", "t1_stderr", "thresholds"),
    "smallsigma.nc": ("t1", "t1_stderr", "t1_crossed", "rho2_exponent", "rho2_exponent_stderr", "regularizations"),
    "boxlength.nc": ("fit_from", "t1_definition"),
}


def test_box_counts_of_every_box_length_match_the_rho2_observable():
    """boxlength's <rho^2> from stored positions is the rho2 observable at M boxes,
    for box counts that do and do not divide L, with particles on box edges and at 0."""
    from granjax import observables

    module = ex.discover()["boxlength"].module
    rng = np.random.default_rng(4)
    x = rng.uniform(0, 48.0, (2, 64))
    x[0, :6] = [0.0, 6.0, 12.0, 47.999, 24.0, 24.0]  # box edges at M = 8 and M = 4, two particles at one point
    x = np.sort(x, axis=1)
    state = state_from_arrays(x, rng.normal(size=x.shape), 48.0)
    boxes = [1, 4, 7, 8, 48, 192]
    got = module.box_rho2(x[:, None, :], 48.0, boxes)
    for index, m in enumerate(boxes):
        want = np.asarray(observables.measure(state, "rho2", boxes=m)["rho2"])
        np.testing.assert_allclose(got.values[index, :, 0], want, rtol=1e-12)
    assert [module.box_count(20000, b) for b in (0.25, 1.0, 64.0)] == [80000, 20000, 312]


def test_late_time_convergence_rule():
    converge = ex.discover()["latetime"].module.converge
    times = 2000.0 * 2 ** np.arange(6)
    errors = np.full(6, 0.01)
    flat = converge(times, -2.0 + 0.001 * np.arange(6), errors)
    assert flat == ("converged", pytest.approx(-1.995), 0.01)  # the last value and its error
    geometric = -2.2 + 0.5 * 0.5 ** np.arange(6)  # Aitken's extrapolation is exact for a geometric approach
    verdict, limit, error = converge(times, geometric, errors)
    # last - quarter = 0.5 (2^-5 - 2^-3) = -0.047 is beyond 2 sqrt(2) 0.01; the step to the limit is -2^-6,
    # and the error is the last one's plus the size of that step
    assert verdict == "converging" and limit == pytest.approx(-2.2) and error == pytest.approx(0.01 + 2.0**-6)
    assert converge(times, -1.0 - 0.2 * np.arange(6), errors) == ("not converged", pytest.approx(np.nan, nan_ok=True),
                                                                  pytest.approx(np.nan, nan_ok=True))
    assert converge(times[:2], geometric[:2], errors[:2])[0] == "too few times"
    # a time without a fit is left out: without t_last / 4 the nearest times are a factor 2 off, too far
    with_gaps = np.where(np.arange(6) == 3, np.nan, geometric)
    assert converge(times, with_gaps, errors)[0] == "too short a run"
    assert converge(times, np.where(np.arange(6) == 0, np.nan, geometric), errors) == (
        "converging", pytest.approx(-2.2), pytest.approx(0.01 + 2.0**-6))  # an early gap does not matter


@pytest.mark.parametrize("filename", FITTED)
def test_fits_are_stored_as_attributes(tiny_gallery, filename):
    attrs = open_dataset(tiny_gallery / filename).attrs
    for key in FITTED[filename]:
        assert key in attrs, key


GLOBAL_ATTRIBUTES = ("Conventions", "title", "source", "history", "references", "comment", "granjax_version",
                     "jax_version", "jaxlib_version", "device", "x64", "wall_time_s", "model")


def test_every_experiment_dataset_carries_the_global_attributes(tiny_gallery):
    files = sorted(tiny_gallery.glob("*.nc")) + sorted((tiny_gallery / study.PIECES).glob("*.nc"))
    assert len(files) > len(PAPER_FIGURES)
    for path in files:
        attrs = open_dataset(path).attrs
        missing = [key for key in GLOBAL_ATTRIBUTES if key not in attrs]
        assert not missing, (path.name, missing)
        assert attrs["history"].strip() and attrs["wall_time_s"] >= 0, path.name


def test_sticky_tiny_exponent_is_near_two_thirds(tiny_gallery):
    data = open_dataset(tiny_gallery / "S3deltas.nc")
    attrs = data.attrs
    # L = 200 and t <= 60: a rough check only; quick and full runs are tighter
    assert abs(attrs["sticky_rho2_exponent"] - 2 / 3) < 0.25
    # the stored exponent is the log-log least-squares slope of the stored sticky <rho^2> on fit_from <= t
    fit_from = ex.discover()["S3deltas"].config("tiny")["fit_from"]
    times = data["time"].values
    window = times >= fit_from
    (slope, _), covariance = np.polyfit(np.log(times[window]), np.log(data["rho2"].sel(case="sticky").values[window]),
                                        1, cov=True)
    assert attrs["sticky_rho2_exponent"] == pytest.approx(slope, rel=1e-10)
    assert attrs["sticky_rho2_exponent_stderr"] == pytest.approx(np.sqrt(covariance[0, 0]), rel=1e-8)


def test_comparison_runs_are_shared_and_reused(tiny_gallery, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the cached comparison run should have been reused")

    monkeypatch.setattr(study, "ensemble", refuse)
    (sticky, sticky_config), (granular, _) = study.comparison_ensembles(
        {**study.COMPARISON["tiny"], "mode": "tiny"}, tiny_gallery)
    assert sticky_config["mode"] == "tiny"
    assert sticky.attrs["realizations"] == study.COMPARISON["tiny"]["sticky"]["realizations"]
    assert "P_rho" in granular


def test_run_note_names_small_runs():
    config = dict(length=200, realizations=2, mode="tiny")
    assert study.run_note(config, "L = 20000").startswith("TINY run (L = 200, 2 realizations; small L")
    assert study.run_note({**config, "mode": "full"}) == "full run: L = 200, 2 realizations"


def test_scaling_figure_draws_curves_inset_and_note(tmp_path):
    x = np.geomspace(1, 100, 20)
    curves = [plot.Curve(x, x**-0.5 / t, f"t = {t}") for t in (1, 2)]
    collapsed = [plot.Curve(x, x**-0.5), plot.power_law_guide(x, -0.5, (1.0, 1.0))]
    figure = plot.scaling_figure(curves, collapsed, xlabel="x", ylabel="y", inset_xlabel="z", inset_ylabel="f",
                                 note="TINY run")
    main_axes = figure.axes[0]
    assert len(main_axes.lines) == 2 and len(main_axes.child_axes) == 1
    assert len(main_axes.child_axes[0].lines) == 2
    assert any(text.get_text() == "TINY run" for text in figure.texts)
    assert plot.save(figure, tmp_path / "a" / "f.png").read_bytes()[:8] == PNG_SIGNATURE


def test_log_axes_skip_points_they_cannot_show():
    figure = Figure()
    axes = figure.add_subplot()
    plot.draw(axes, [plot.Curve(np.array([0.0, 1.0, 2.0, 3.0]), np.array([1.0, -1.0, np.nan, 2.0]))])
    assert list(axes.lines[0].get_xdata()) == [3.0]
    assert len(plot.power_law_guide(np.array([-1.0, 0.0]), 1.0, (1.0, 1.0)).x) == 0


def synthetic_dataset():
    """A dataset with simulate's layout: realization, time, and observable axes."""
    rng = np.random.default_rng(0)
    times = np.array([1.0, 10.0, 100.0])
    shape = (3, times.size)
    run_length = np.arange(1, 51)
    return xr.Dataset(
        dict(rho2=(("realization", "time"), 1 + times ** (2 / 3) * rng.uniform(0.9, 1.1, shape)),
             kinetic_energy=(("realization", "time"), times ** (-2 / 3) * np.ones(shape)),
             E=(("realization", "time", "run_length"), np.exp(-run_length[None, None] / times[None, :, None] ** 0.66)
                * np.ones(shape)[..., None])),
        coords=dict(realization=np.arange(3), time=times, run_length=run_length),
        attrs=dict(model="sticky", length=50.0),
    )


def test_quicklook_and_plot_command(tmp_path, capsys):
    path = tmp_path / "synthetic.nc"
    synthetic_dataset().to_netcdf(path)
    assert main(["plot", str(path)]) == 0
    assert capsys.readouterr().out.strip() == str(path.with_suffix(".png"))
    assert path.with_suffix(".png").read_bytes()[:8] == PNG_SIGNATURE
    assert len(plot.quicklook(synthetic_dataset()).axes) == 3


def test_quicklook_of_a_simulate_dataset():
    data = simulate(StickyGas(), initial_state(0, 100, 100.0, 2), SaveAt((1.0, 5.0)))
    figure = plot.quicklook(data)
    assert [axes.get_title() for axes in figure.axes] == [
        "rho2", "kinetic_energy", "P_rho", "E", "O", "C_rhorho", "S_rhorho", "C_vv"]


def test_plot_command_rejects_bad_input(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "missing.nc")]) == 2
    empty = tmp_path / "empty.nc"
    xr.Dataset(dict(other=("time", [1.0])), coords=dict(time=[1.0])).to_netcdf(empty)
    assert main(["plot", str(empty)]) == 2
    assert "none of the observables" in capsys.readouterr().err


def test_demo_writes_dataset_and_figure(tmp_path):
    config = dict(length=200, realizations=2, times=(1.0, 10.0, 30.0), r0=0.5, delta=0.05, sigma=3.0, seed=0)
    data_path, figure_path = run_demo(tmp_path / "demo", config)
    assert (data_path.name, figure_path.name) == ("demo.nc", "demo.png")
    data = open_dataset(data_path)
    assert list(data["model"].values) == ["sticky", "granular"]
    assert data["rho2"].dims == ("model", "realization", "time")
    assert figure_path.read_bytes()[:8] == PNG_SIGNATURE
    assert main(["plot", str(data_path), "--output", str(tmp_path / "look.png")]) == 0


def test_run_and_demo_parsers():
    from granjax.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["run", "all"]).mode == "quick"
    assert parser.parse_args(["run", "xt", "--full", "--output", "d"]).mode == "full"
    with pytest.raises(SystemExit):
        parser.parse_args(["run", "xt", "--full", "--tiny"])
    assert parser.parse_args(["demo"]).output == "results/demo"


def _f1_samples(times, rho, exponent, realizations=12, seed=0, excess=None, shifted=None):
    """Binned P(rho, t) of realizations whose f1(z) = z^exponent exp(-z^3) carries 2% noise,
    with a steep excess ~ rho^-3, ``excess`` times f1 at rho = 1, and one time ``shifted`` by 30%."""
    rng = np.random.default_rng(seed)
    samples = np.empty((realizations, len(times), rho.size))
    for i, t in enumerate(times):
        z = rho / t ** (2 / 3)
        p = t ** (-4 / 3) * z**exponent * np.exp(-(z**3))
        if excess:
            p = p + excess * t ** (-4 / 3) * z[0] ** exponent * rho**-3.0
        if shifted == i:
            p = 1.3 * p
        samples[:, i] = p * (1 + 0.02 * rng.standard_normal((realizations, rho.size)))
    return samples


def test_pmass_fit_keeps_the_small_z_law_and_pools_only_collapsing_times():
    module = ex.discover()["pmass"].module
    times = np.array([200.0, 400.0, 800.0, 1600.0, 3200.0])
    rho = np.unique(np.round(np.geomspace(1, 2000, 40)))
    found = module.small_density_fit(_f1_samples(times, rho, -0.5), rho, times, z_max=0.3)
    # f1 = z^-1/2 e^(-z^3): the local slope -1/2 - 3 z^3 is flat within the tolerance below z = 0.3
    assert found["exponent"] == pytest.approx(-0.5, abs=0.03) and found["stderr"] < 0.01
    assert found["pooled"].all() and np.all(found["hi"][np.isfinite(found["hi"])] <= 0.3)
    # the excess of boxes with a few particles stays below the fitted window
    steep = module.small_density_fit(_f1_samples(times, rho, -0.5, excess=5.0), rho, times)
    assert steep["exponent"] == pytest.approx(-0.5, abs=0.1)
    assert np.nanmin(steep["lo"] * times ** (2 / 3)) > 3.0  # the window starts above rho = 3
    # a time whose curve sits 30% above the others does not collapse and is not pooled
    odd = module.small_density_fit(_f1_samples(times, rho, -0.5, shifted=1), rho, times)
    assert not odd["pooled"][1] and odd["pooled"][[0, 2, 3, 4]].all()
    assert odd["chi2"][1] > 100 * np.nanmax(odd["chi2"][[0, 2, 3, 4]])


def test_epgp_growth_exponent_on_the_flat_range_of_its_local_slope():
    module = ex.discover()["epgp"].module
    times = 200.0 * 2 ** (np.arange(9) / 2)
    rng = np.random.default_rng(1)
    # t^0.9 up to t = 400, then t^(2/3): the flat range is the later one
    law = np.where(times <= 400, (times / 400) ** 0.9, (times / 400) ** (2 / 3))
    samples = 10 * law * (1 + 0.01 * rng.standard_normal((10, times.size)))
    found, error = module.growth_exponent(samples, times)
    assert found.exponent == pytest.approx(2 / 3, abs=0.02) and found.lo == 400.0 and found.hi == times[-1]
    # by hand: the delete-one jackknife of the log-log slope of the mean on 400 <= t <= the last time
    window = times >= 400.0
    partial = np.array([np.polyfit(np.log(times[window]), np.log(np.delete(samples, i, axis=0).mean(0)[window]), 1)[0]
                        for i in range(10)])
    assert error == pytest.approx(np.sqrt(9 / 10 * np.sum((partial - partial.mean()) ** 2)), rel=1e-8)
    assert 0 < error < 0.02
    lowest, _ = module.growth_exponent(samples, times, "lowest")
    assert lowest.lo == times[0]


def test_pieces_and_datasets_name_the_kernel_that_made_them(monkeypatch):
    """A piece made by another kernel (its sources changed) is not taken for this one's."""
    from granjax import SaveAt
    from granjax.granular import native

    model = study.granular_gas(0.5, 0.05, 3.0)
    saveat = SaveAt(np.array([1.0]), ("rho2",))
    if not native.available():
        pytest.skip(f"native engine unavailable: {native.unavailable_reason()}")
    assert model.provenance()["kernel"] == native._build.source_digest()
    assert len(native._build.source_digest()) == 16
    before = study.piece_key(model, 50, 0, 1, saveat)
    monkeypatch.setattr(native._build, "source_digest", lambda: "0" * 16)
    assert study.piece_key(model, 50, 0, 1, saveat) != before


def test_fewer_realizations_first_are_the_first_pieces_of_the_larger_run(tmp_path, monkeypatch):
    """With piece_realizations, R = 2 then R = 3 computes realization 2 alone the second time, and the merged
    run is the one-piece run of all three, bit for bit."""
    model = study.granular_gas(0.5, 0.1, 3.0)
    config = dict(length=60, seed=3, mode="tiny", piece_realizations=2)
    times = (2.0, 6.0)
    whole = study.ensemble(model, dict(config, realizations=3, piece_realizations=3), times, ("rho2",))
    study.ensemble(model, dict(config, realizations=2), times, ("rho2",), output_dir=tmp_path)
    calls = []
    simulate_once = study.simulate
    monkeypatch.setattr(study, "simulate", lambda **job: calls.append(job) or simulate_once(**job))
    blocked = study.ensemble(model, dict(config, realizations=3), times, ("rho2",), output_dir=tmp_path)
    assert [job["first_realization"] for job in calls] == [2]
    assert calls[0]["state"].realizations == 1
    assert blocked["realization"].values.tolist() == [0, 1, 2]
    for name in ("rho2", "collisions"):
        np.testing.assert_array_equal(blocked[name].values, whole[name].values)
    assert blocked.attrs["realizations"] == 3


def test_run_realizations_replace_the_modes_number():
    from granjax.cli import build_parser

    assert build_parser().parse_args(["run", "smallsigma", "--full", "--realizations", "4"]).realizations == 4
    smallsigma = ex.discover()["smallsigma"]
    config = smallsigma.config("full", 4)
    assert config["realizations"] == 4 and config["piece_realizations"] == smallsigma.module.FULL["piece_realizations"]
    assert smallsigma.config("full")["realizations"] == smallsigma.module.FULL["realizations"]
    with pytest.raises(InputError, match="realizations"):
        smallsigma.config("full", 0)


def test_convergence_against_a_reference_regularization_reads_the_study_pieces(tiny_gallery):
    """A plan with a reference compares v_e = f delta with that regularization's run to the study's last time
    (the study's own piece), on t <= until, paired on the same initial states."""
    module = ex.discover()["smallsigma"].module
    config = ex.discover()["smallsigma"].config("tiny")
    plan = next(plan for plan in config["convergence"] if "reference" in plan)
    (sigma,), (until,), (floor,) = plan["sigmas"], plan["until"], plan["floors"]
    delta = config["deltas"][0]
    table = xr.open_dataset(tiny_gallery / "smallsigma_convergence.nc")
    row = int(np.flatnonzero((table["reference"].values == module._rule_label(plan["reference"]))
                             & np.isclose(table["parameter"].values, floor))[0])
    reference = study.ensemble(module.gas(config, delta, sigma, plan["reference"]), config, config["times"],
                               ("rho2",), output_dir=tiny_gallery)
    times = [t for t in config["times"] if t <= until]
    compared = study.ensemble(module.gas(config, delta, sigma, ("elastic velocity", floor)), config, times,
                              ("rho2",), output_dir=tiny_gallery)
    reference = reference.sel(time=times)
    paired = compared["rho2"].values - reference["rho2"].values
    spread = paired.std(axis=0, ddof=1) / np.sqrt(paired.shape[0])
    ratio = np.abs(paired.mean(axis=0)) / np.where(spread > 0, spread, np.nan)
    expected = np.nanmax(ratio) if np.isfinite(ratio).any() else 0.0
    assert table["until"].values[row] == times[-1] < config["times"][-1]
    assert table["collision_ratio"].values[row] != 1.0  # the two regularizations part, so the ratio tells
    assert table["paired_effect_over_error"].values[row] == pytest.approx(expected, rel=1e-12)
    assert table["collision_ratio"].values[row] == pytest.approx(
        compared["collisions"].values[:, -1].mean() / reference["collisions"].values[:, -1].mean(), rel=1e-12)
