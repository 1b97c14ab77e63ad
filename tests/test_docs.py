"""The README and docs/ stay short, linked and in step with the code."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "docs" / "reports").glob("*.md"))]
README_MAX_LINES = 200

# [text](target), ![alt](target) (an optional "title" after the target is dropped),
# and the src/href of inline HTML.
_MARKDOWN_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HTML_LINK = re.compile(r"""\b(?:src|href)\s*=\s*["']([^"']+)["']""")
_FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
_INLINE_CODE = re.compile(r"`[^`\n]*`")


def _prose(text: str) -> str:
    """The page without code blocks and inline code, where brackets are not links."""
    return _INLINE_CODE.sub("", _FENCE.sub("", text))


def _links(page: Path) -> list[str]:
    text = _prose(page.read_text(encoding="utf-8"))
    return _MARKDOWN_LINK.findall(text) + _HTML_LINK.findall(text)


def _anchors(page: Path) -> set[str]:
    """GitHub's anchors of the headings of a markdown page."""
    anchors, seen = set(), {}
    for line in _FENCE.sub("", page.read_text(encoding="utf-8")).splitlines():
        match = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not match:
            continue
        slug = re.sub(r"[^\w\- ]", "", match.group(1).replace("`", "").strip().lower()).replace(" ", "-")
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        anchors.add(slug if count == 0 else f"{slug}-{count}")
    return anchors


def _ignored_by_git(path: Path) -> bool:
    """True when git ignores ``path`` (e.g. results/), so it cannot be in the repository."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        return False
    result = subprocess.run(["git", "-C", str(ROOT), "check-ignore", "-q", str(path)],
                            capture_output=True)
    return result.returncode == 0


def _local_targets():
    for page in PAGES:
        for target in _links(page):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I) or target.startswith("//"):
                continue  # http:, https:, mailto:, ...
            yield page, target


def test_there_are_pages_with_links():
    assert (ROOT / "README.md").exists()
    assert len(PAGES) > 1
    assert any(True for _ in _local_targets())


@pytest.mark.parametrize("page", PAGES, ids=lambda page: page.relative_to(ROOT).as_posix())
def test_every_relative_link_and_image_resolves_to_a_file_in_the_repository(page):
    broken = []
    for target in (t for p, t in _local_targets() if p == page):
        path_part, _, anchor = target.partition("#")
        path = (page.parent / unquote(path_part)).resolve() if path_part else page
        if ROOT not in path.parents and path != ROOT:
            broken.append(f"{target}: outside the repository")
        elif not path.exists():
            broken.append(f"{target}: no such file")
        elif _ignored_by_git(path):
            broken.append(f"{target}: ignored by git, so not in the repository")
        elif anchor and path.suffix == ".md" and anchor not in _anchors(path):
            broken.append(f"{target}: no heading with anchor #{anchor}")
    assert not broken, f"{page.relative_to(ROOT)}: " + "; ".join(broken)


def test_readme_is_short():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines, at most {README_MAX_LINES}"


def test_observables_page_is_generated_from_the_code():
    from granjax.paper.docs import observables_page

    page = ROOT / "docs" / "observables.md"
    assert page.exists(), "docs/observables.md is missing: run `python -m granjax.paper.docs`"
    assert page.read_text(encoding="utf-8") == observables_page(), (
        "docs/observables.md is stale: run `python -m granjax.paper.docs` and commit the result")


def test_observables_page_lists_every_observable():
    from granjax import observables
    from granjax.paper.docs import observables_page

    text = observables_page()
    for name in observables.ALL:
        assert f"| `{name}` |" in text


def _cli_flags() -> dict[str, set[str]]:
    """{"evolve": {"--model", ...}, "bench granular": {...}, ...} from the granjax parser."""
    import argparse

    from granjax.cli import build_parser

    flags: dict[str, set[str]] = {}

    def walk(parser, command):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    walk(sub, f"{command} {name}".strip())
            elif command:
                flags.setdefault(command, set()).update(
                    option for option in action.option_strings if option.startswith("--") and option != "--help")

    walk(build_parser(), "")
    return {command: options for command, options in flags.items() if not any(
        other.startswith(command + " ") for other in flags)}


def _readme_cheat_sheet() -> dict[str, set[str]]:
    """The synopsis block under "## Command line": {command: flags it shows}."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Command line", 1)[1]
    block = re.search(r"^```text\n(.*?)^```", section, re.S | re.M).group(1)
    sheet: dict[str, set[str]] = {}
    command = None
    for line in block.splitlines():
        if line.startswith("granjax "):
            words = []
            for word in line.split()[1:]:
                if word.startswith(("-", "[", "{")) or word.isupper() or "." in word:
                    break
                words.append(word)
            command = " ".join(words)
            sheet.setdefault(command, set())
        if command is not None:
            sheet[command].update(re.findall(r"--[a-z][a-z0-9-]*", line))
    return sheet


def test_readme_cheat_sheet_shows_every_command_with_exactly_its_flags():
    cli, sheet = _cli_flags(), _readme_cheat_sheet()
    assert set(sheet) == set(cli), f"README commands {sorted(sheet)} != CLI commands {sorted(cli)}"
    for command, options in cli.items():
        assert sheet[command] == options, (
            f"granjax {command}: missing in README {sorted(options - sheet[command])}, "
            f"not in the CLI {sorted(sheet[command] - options)}")


def test_reproduction_page_matches_the_published_data():
    from granjax.paper.docs import FULL_DATA, REPRODUCTION_PAGE
    from granjax.paper.reproduction import reproduction_page

    if not FULL_DATA.is_dir():
        pytest.skip("no published full-size data (docs/data/full)")
    assert REPRODUCTION_PAGE.read_text(encoding="utf-8") == reproduction_page(FULL_DATA), (
        "docs/reproduction.md is stale: run `python -m granjax.paper.docs reproduction`")


def _analysed_names():
    from granjax.paper import experiments
    from granjax.paper.docs import FULL_DATA

    return sorted(name for experiment in experiments.discover().values()
                  for name in getattr(experiment.module, "ANALYSES", {}) if (FULL_DATA / name).exists())


@pytest.mark.parametrize("name", _analysed_names())
def test_published_datasets_hold_their_current_analysis(tmp_path, name):
    """The analysis of each published dataset, rerun on it, gives its published attributes
    (else `python -m granjax.paper.docs reanalyse` is due), and reanalyse keeps the run's
    provenance."""
    import numpy as np

    from granjax.dataset import open_dataset
    from granjax.paper.docs import FULL_DATA, reanalyse

    docs = tmp_path / "docs"
    (docs / "data" / "full").mkdir(parents=True)
    shutil.copy(FULL_DATA / name, docs / "data" / "full" / name)
    with open_dataset(FULL_DATA / name) as published:
        before = dict(published.attrs)
    written = reanalyse([Path(name).stem], docs)
    assert docs / "data" / "full" / name in written
    assert any(path.suffix == ".png" and path.parent == docs / "figures" / "full" for path in written)
    with open_dataset(docs / "data" / "full" / name) as again:
        after = dict(again.attrs)
    for key in ("experiment_command", "experiment_wall_time_s", "published_from", "thinned"):
        assert after[key] == before[key], key
    assert "reanalysed" in after
    fitted = [key for key in before if key.startswith("t1") or key.endswith("exponent")]
    assert fitted, name
    for key in fitted:
        if isinstance(before[key], str):
            assert after[key] == before[key], key
        else:
            np.testing.assert_allclose(np.asarray(after[key], float), np.asarray(before[key], float), rtol=1e-9,
                                       equal_nan=True, err_msg=f"{name} {key}: run `python -m granjax.paper.docs "
                                                               "reanalyse`")


def test_reanalyse_refuses_an_unknown_name(tmp_path):
    from granjax.errors import InputError
    from granjax.paper.docs import reanalyse

    with pytest.raises(InputError, match="no published dataset with an analysis for nope"):
        reanalyse(["nope"], tmp_path)


def _small_sigma_dataset(t1_by_sigma: dict, exponents: dict, last_time: float = 1e4):
    """A smallsigma dataset as the experiment publishes it: per granular case (sigma)
    t_1 = (value, jackknife error) at every threshold, censored at last_time where the
    value is inf, and (exponent, jackknife error, systematic) per case and for the sticky gas."""
    import numpy as np
    import xarray as xr

    from granjax.paper import analysis

    thresholds = np.array(analysis.CROSSOVER_THRESHOLDS)
    sigmas = list(t1_by_sigma)
    cases = ["sticky"] + [f"sigma = {s:g}" for s in sigmas]
    shape = (len(sigmas) + 1, thresholds.size)
    value, stderr = (np.full(shape, np.nan) for _ in range(2))
    for row, sigma in enumerate(sigmas, 1):
        value[row], stderr[row] = t1_by_sigma[sigma]
    censored = ~np.isfinite(value)
    value[censored] = np.nan
    fields = dict(t1=value, t1_stderr=stderr, t1_survival_median=value, t1_crossed=np.where(censored, 0, 8),
                  t1_lower_bound=np.where(censored, last_time, np.nan))
    fitted = ["sticky"] + sigmas
    return xr.Dataset(
        {name: (("case", "threshold"), data) for name, data in fields.items()},
        coords=dict(case=cases, threshold=thresholds, time=[1.0, last_time], realization=np.arange(8),
                    sigma=("case", [np.nan] + sigmas), delta=("case", [np.nan] + [0.004] * len(sigmas))),
        attrs=dict(n=20000, realizations=8, regularizations="v_e = 0.01 delta", fit_window="10 <= t <= t_1",
                   fit_window_variants="t >= 10, 30, 100",
                   **{key: np.array([exponents[c][i] for c in fitted]) for i, key in enumerate(
                       ("rho2_exponent", "rho2_exponent_jackknife_stderr", "rho2_exponent_systematic"))}))


@pytest.mark.parametrize("t1, verdict", [
    # t_1 at sigma 1/5, 1/4, 3, inf: growing below sigma 3, censored at 1e4 below it
    ((float("inf"), float("inf"), 500.0, 300.0), "reproduced"),
    ((2000.0, 1900.0, 500.0, 300.0), "reproduced"),
    # an inversion: sigma 1/5 crosses 2 errors before sigma 3
    ((200.0, 1900.0, 500.0, 300.0), "not reproduced"),
    # ordered, but sigma 1/5 not 2 errors above sigma 3
    ((560.0, 540.0, 500.0, 300.0), "not decidable at this statistics"),
])
def test_the_small_sigma_rows_decide_by_their_rules(tmp_path, t1, verdict):
    from granjax.paper.docs import FULL_DATA
    from granjax.paper.reproduction import CLAIMS

    if not (FULL_DATA / "xt_crossover.nc").exists():
        pytest.skip("no published full-size data (docs/data/full)")
    for name in ("xt_crossover", "mntdel0.001"):
        shutil.copy(FULL_DATA / f"{name}.nc", tmp_path / f"{name}.nc")
    sigmas = (0.2, 0.25, 3.0, float("inf"))
    exponents = {"sticky": (0.665, 0.004, 0.002), 0.2: (0.67, 0.01, 0.005), 0.25: (0.75, 0.01, 0.01),
                 3.0: (0.66, 0.01, 0.01), float("inf"): (0.6, 0.02, 0.01)}
    dataset = _small_sigma_dataset({s: (value, 0.05 * value) for s, value in zip(sigmas, t1)}, exponents)
    dataset.to_netcdf(tmp_path / "smallsigma.nc")
    trend, growth = (claim for claim in CLAIMS if "smallsigma" in claim.needs)
    assert trend.measure(tmp_path).verdict == verdict
    found = growth.measure(tmp_path)
    # sigma 1/5 agrees with 2/3, sigma 1/4 is 0.083 away with an error 0.014: one part fails
    assert found.verdict == "not reproduced" and "1/5: reproduced" in found.reason and "1/4: not reproduced" in found.reason
    assert found.value == "1/5: 0.67 ± 0.01 ± 0.01 (sys); 1/4: 0.75 ± 0.01 ± 0.01 (sys)"
    assert "sticky on the same initial states 0.67 ± 0.00" in found.method


def test_publish_reads_the_wall_time_and_the_arguments_of_each_run_from_its_log(tmp_path):
    import xarray as xr
    from matplotlib.figure import Figure

    from granjax.dataset import open_dataset, write_netcdf
    from granjax.paper.docs import publish

    run = tmp_path / "run"
    run.mkdir()
    Figure(figsize=(2, 1)).savefig(run / "smallsigma.png")
    for name in ("smallsigma", "smallsigma_convergence", "latetime"):
        write_netcdf(xr.Dataset({"rho2": ("time", [1.0, 2.0])}, coords=dict(time=[1.0, 2.0])), run / f"{name}.nc")
    log = tmp_path / "run.log"
    log.write_text("== smallsigma (full): ...\n=== smallsigma rc=0 wall=8123 s args=--realizations 4\n"
                   "=== latetime rc=0 wall=355 s\n=== xt rc=1 wall=3 s\n")
    publish(run, tmp_path / "docs", log)
    published = {name: open_dataset(tmp_path / "docs" / "data" / "full" / f"{name}.nc").attrs
                 for name in ("smallsigma", "smallsigma_convergence", "latetime")}
    for name in ("smallsigma", "smallsigma_convergence"):
        assert published[name]["experiment_command"] == "granjax run smallsigma --full --realizations 4"
        assert published[name]["experiment_wall_time_s"] == 8123.0
    assert published["latetime"]["experiment_command"] == "granjax run latetime --full"
    assert published["latetime"]["experiment_wall_time_s"] == 355.0
